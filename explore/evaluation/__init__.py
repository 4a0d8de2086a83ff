"""Evaluation: policies on fixed maps and starts, metrics, reports."""
