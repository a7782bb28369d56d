"""`reach denoise`: clean and in-paint recorded takes, by the trained model or by the filters
labs use (filters.py), written as a new session (writer.py) and measured against simulated
truth (truth.py). The Python API is reach.denoise.api."""
