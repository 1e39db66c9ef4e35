"""Synthetic urban drive simulator: vehicle trajectory (``trajectory``) and sensors (``sensors``)."""
