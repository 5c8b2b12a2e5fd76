"""Calibrated built-in suites: human behaviours (``val14``) and the interPlan long tail."""
