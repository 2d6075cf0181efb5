"""What collides: collision matrices and tensors from geometry, recordings, and the `sim` CLI."""
