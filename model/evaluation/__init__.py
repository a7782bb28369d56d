"""Measuring trained models: `reach evaluate` and `reach ablate`, their data, references,
baselines, measures' reports and the `learned` verdict."""
