"""nsm-agent: the neuro-symbolic agent of the benchmark.

It learns a PDDL domain from demonstration node transitions (clingo), grounds it in object
poses (scikit-learn) and plans (Fast Downward, pyperplan, Metric-FF) (:mod:`.symbolic`);
perceives 3-D block positions from the two cameras (:mod:`.perception`); runs each learned
operator as four diffusion sub-policies with learned terminations (:mod:`.skills`); and
puts them together as the harness's agent :class:`~nsm_agent.agent.NSMAgent`
(:mod:`.agent`), trained from one NSM collection by ``nsm-agent train`` (:mod:`.training`).
The names exported here are the symbolic API::

    from nsm_agent import learn_domain, LearnedDomain, plan

    learned = learn_domain("node_transitions.json", "out/")      # or LearnedDomain.load("out/")
    problem = learned.problem_from_poses(initial_objects, goal_objects)
    result = plan(learned.domain_pddl, problem)                  # validated Plan
    for step in result.steps:
        print(learned.step_objects(step))                        # moved / onto / source

Names are imported lazily, so ``import nsm_agent`` stays cheap.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

__version__ = "0.1.0"

_EXPORTS = {
    "learn_domain": "nsm_agent.symbolic.learned_domain",
    "LearnedDomain": "nsm_agent.symbolic.learned_domain",
    "StepObjects": "nsm_agent.symbolic.learned_domain",
    "LearnerConfig": "nsm_agent.symbolic.learner.search",
    "NoModelError": "nsm_agent.symbolic.learner.search",
    "VerificationError": "nsm_agent.symbolic.learner.verify",
    "GraphFormatError": "nsm_agent.symbolic.graph",
    "read_node_transitions": "nsm_agent.symbolic.graph",
    "GroundingError": "nsm_agent.symbolic.grounding",
    "PDDLError": "nsm_agent.symbolic.pddl_io",
    "plan": "nsm_agent.symbolic.planners",
    "Plan": "nsm_agent.symbolic.planners",
    "PlanStep": "nsm_agent.symbolic.planners",
    "PlannerError": "nsm_agent.symbolic.planners",
    "PlannerNotFoundError": "nsm_agent.symbolic.planners",
    "PlannerTimeoutError": "nsm_agent.symbolic.planners",
    "UnsolvableProblemError": "nsm_agent.symbolic.planners",
    "InvalidPlanError": "nsm_agent.symbolic.planners",
    "installed_planners": "nsm_agent.symbolic.planners",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'nsm_agent' has no attribute {name!r}")
