"""The studio: a local web page to label and review takes (`reach studio`)."""
