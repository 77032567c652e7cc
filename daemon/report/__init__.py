"""Per-run metrics, tables, significance tests and paper-style figures."""
