"""The viewer stage: episodes, their scene graphs and a run's learning curves as Rerun recordings."""
