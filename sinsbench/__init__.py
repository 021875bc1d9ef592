"""sinsbench: pre-launch compensation of a strapdown INS block with Earth's gravity and rate.

The core (this package's models and estimators) does no I/O: arrays in, numbers out.
"""

__version__ = "0.1.0"
