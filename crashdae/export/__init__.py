"""Export of the symbolic model: C code generation and compiled evaluation."""
