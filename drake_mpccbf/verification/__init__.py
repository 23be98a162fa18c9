"""Safety checks: run metrics against ground truth (more in later issues)."""
