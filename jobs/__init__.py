"""What each robot does: parts, plies, courses and joint trajectories sampled every 4 ms."""
