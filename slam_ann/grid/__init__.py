"""Occupancy grids: the grid geometry, batched ray casting into cells, the occupancy update."""
