"""Package data: the built-in worlds (polygons, ground-truth maps, default routes)."""
