"""Symbolic layer: graphs, bisimulation, the ASP domain learner, PDDL, grounding, planners."""
