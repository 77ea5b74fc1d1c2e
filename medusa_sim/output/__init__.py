"""What a run leaves behind: metrics, trajectory table, Rerun log, offscreen video, validate and sweep.
"""
