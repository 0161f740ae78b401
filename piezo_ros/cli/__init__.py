"""Command-line tools that are not nodes."""
