"""Labelling takes: the label store, the one label decision, the automatic proposal, review
and the marker goals."""
