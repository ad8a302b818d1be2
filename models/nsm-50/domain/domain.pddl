; Learned by nsm-agent from node_transitions.json, graph feasible/blocks-1-2-3 (27 nodes, 78 edges).
(define (domain nsm-learned)
  (:requirements :strips)
  (:predicates (p1 ?x1 ?x2) (p2 ?x1 ?x2))
  (:action move
    :parameters (?x1 ?x2 ?x3)
    :precondition (and (p1 ?x1 ?x1) (p1 ?x1 ?x3) (p1 ?x2 ?x2) (p2 ?x1 ?x2) (p2 ?x1 ?x3))
    :effect (and (p1 ?x1 ?x2) (p1 ?x3 ?x3) (not (p1 ?x1 ?x3)) (not (p1 ?x2 ?x2))))
)
