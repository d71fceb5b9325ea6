"""Closed-loop perching simulation (issue 5): plants, estimation, control, trials and statistics."""
