"""Encoder-only estimation of the body twist, slip ratios and pose (eq. 14-18, 23)."""
