"""Running episodes: the loop, one run per results file, executors, energy, video, provenance."""
