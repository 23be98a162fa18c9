"""Safety checks and campaigns: one-step invariance, the target matrix, baseline comparisons."""
