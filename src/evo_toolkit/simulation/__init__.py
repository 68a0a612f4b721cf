"""Dataset engine: procedural renderer, 6-DoF trajectories, event simulator, dataset writer, statistics."""
