"""The ASP domain learner (clingo): encodings, search driver and verifier."""
