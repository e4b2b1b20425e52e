"""Symbolic building blocks. Each module adds one physical component to a DAE."""
