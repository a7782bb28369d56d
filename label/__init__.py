"""Labelling takes: the label store, the one label decision, the automatic proposal, review,
the checks against simulated truth and the marker goals."""
