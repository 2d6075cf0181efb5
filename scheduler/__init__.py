"""When each robot runs: exact and learned schedules over collision matrices (boolean arrays only)."""
