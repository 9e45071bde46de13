"""Evaluation reports: ``mov3d eval`` of a checkpoint on a dataset's validation and test splits."""
