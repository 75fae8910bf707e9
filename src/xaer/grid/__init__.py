"""Grids of runs (task × algorithm × variant × seed): planning and the local process
backend (``local``), and the Ray backend (``ray_backend``)."""
