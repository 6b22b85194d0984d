"""The event-to-video baselines' registry names, importable without torch.

Why a module of its own: the command line parses with them before any model is imported, and the training
rule, the CLI and the Snakefile must agree on which baselines can be trained here.
"""

BASELINES = ("e2vid_plus", "hypere2vid", "firenet")  # models.reconstruction.RECONSTRUCTION_METHODS' keys
TRAINABLE_BASELINES = ("e2vid_plus", "hypere2vid")  # FireNet runs with its official weights only
