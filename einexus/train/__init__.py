"""Training: checkpointing that lets an interrupted run resume exactly."""
