"""Command-line interface (``kgm3po``)."""
