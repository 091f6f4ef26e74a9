"""Command-line interface (``sb3-psgail``)."""
