"""The collision core: exact collision matrices between robots from their meshes and poses.

Works on plain arrays (links with ``vertices``/``faces``, poses ``T_world_link (T, L, 4, 4)``).
Light to import: numba, FCL, Ray and PyBullet load only when a function needs them.
"""
