"""One control step: the policy (propose, check, fall back), the one-step safety check and the CBF-QP baseline."""
