"""reach: capture, label, model and evaluate human reach-and-place action."""

__version__ = "0.1.0"
