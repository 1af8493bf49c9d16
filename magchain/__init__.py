"""magchain: statics, inverse planning and design studies for magnetic ball chain robots."""

__version__ = "0.1.0"
