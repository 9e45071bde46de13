"""Evaluation: metrics and (later) reports."""
