"""What a run leaves behind: metrics.json, trace.npz, plots and tables."""
