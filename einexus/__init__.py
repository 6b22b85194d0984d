"""einexus: the reproducibility workflow for EI-Nexus (event-image local feature matching)."""

__version__ = "0.1.0"
