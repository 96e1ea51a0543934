"""Tracks: geometry (centerline, curvature, width, Frenet projection), files (JSON segments or
control points, CSV) and the validity check."""
