"""Evaluation: the paper's keypoint, descriptor, matching, homography and relative-pose metrics."""
