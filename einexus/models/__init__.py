"""Models for the EI-Nexus pipeline: feature extractors, keypoint post-processing and matchers."""
