"""The controller clock: every program step, schedule move and recording frame is 4 ms."""

DT_S = 0.004  # [s] one program step = one schedule move
