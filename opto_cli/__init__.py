"""opto: an experiment runner for personalizing robot handovers with the Optometrist's Algorithm."""

__version__ = "0.1.0"
