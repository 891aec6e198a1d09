"""macgyver's executive: the CLI, configuration, run loop and monitoring."""

__version__ = "0.1.0"
