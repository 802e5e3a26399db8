"""The input layer: a study file (or dict) and its overrides -> a validated Study -> the table of
configurations."""
