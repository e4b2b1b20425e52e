"""Post-processing: spring fits, energy audits, peaks."""
