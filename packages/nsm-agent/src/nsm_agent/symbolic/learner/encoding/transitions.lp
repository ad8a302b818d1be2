% transitions.lp -- a domain reproduces a graph (shared by the learner and the verifier).
%
% Input facts: node(N), edge(E,N,L,M) (edges numbered 0..), obj(X) (objects 1..K),
% absent(N,X) (object X is not in node N's scene: demonstration graphs over several
% block sets; complete graphs have none),
% ground-action bindings barity(B,A), bval(B,I,X) (parameter I of binding B is object X;
% bval(B,0,0) pads), each edge's candidate bindings cand(E,B) or free(E), and the
% domain: arity/2, fluent/1, static/1, larity/2, pre/4, add/4, del/4, neq/3 (chosen by
% schema.lp or given as facts).
% Output: hold(N,P,X,Y) (fluent atoms true in node N), sval(P,X,Y) (true static atoms),
% asgp(E,I,X) (the ground action of edge E binds parameter I to object X).

gatom(P,0,0) :- arity(P,0).
gatom(P,X,0) :- arity(P,1), obj(X).
gatom(P,X,Y) :- arity(P,2), obj(X), obj(Y).

{ hold(N,P,X,Y) } :- node(N), fluent(P), gatom(P,X,Y), not absent(N,X), not absent(N,Y).
#defined absent/2.
{ sval(P,X,Y) } :- static(P), gatom(P,X,Y).

% Ground actions: bindings of the label's arity that respect its inequalities.
neqviol(L,B) :- neq(L,I,J), bval(B,I,X), bval(B,J,X).
okb(L,B) :- larity(L,A), barity(B,A), not neqviol(L,B).

% A ground action is applicable in N when all its preconditions hold there.
% (An object absent from N's scene takes part in no atom of N and no action there.)
absentb(N,B) :- absent(N,X), bval(B,I,X), I > 0.
app(N,L,B) :- node(N), okb(L,B), not absentb(N,B),
              hold(N,P,X,Y) : pre(L,P,I,J), fluent(P), bval(B,I,X), bval(B,J,Y);
              sval(P,X,Y) : pre(L,P,I,J), static(P), bval(B,I,X), bval(B,J,Y).

% The applicable ground actions of N map one-to-one onto N's outgoing edges, by label.
% An edge's ground action is one of its candidates: cand(E,B) where the driver tied the
% edge to the objects that observably take part in it (anchors.py), any binding of the
% right arity where free(E).
candidate(E,B) :- cand(E,B), edge(E,_,L,_), okb(L,B).
candidate(E,B) :- free(E), edge(E,_,L,_), okb(L,B).
1 { asg(E,B) : candidate(E,B) } 1 :- edge(E,N,L,M).
:- asg(E,B), edge(E,N,L,M), not app(N,L,B).
covered(N,L,B) :- asg(E,B), edge(E,N,L,_).
% (Only where the graph is complete: a demonstration graph lists some edges only.)
:- app(N,L,B), not covered(N,L,B), not partial.
:- asg(E1,B), asg(E2,B), edge(E1,N,L,_), edge(E2,N,L,_), E1 < E2.
#defined partial/0.
#defined cand/2.
#defined free/1.

asgp(E,I,X) :- asg(E,B), bval(B,I,X).
addg(E,P,X,Y) :- edge(E,_,L,_), add(L,P,I,J), asgp(E,I,X), asgp(E,J,Y).
delg(E,P,X,Y) :- edge(E,_,L,_), del(L,P,I,J), asgp(E,I,X), asgp(E,J,Y).

% Successor = (state minus deletes) plus adds; every other atom keeps its value (inertia).
:- edge(E,N,_,M), addg(E,P,X,Y), not hold(M,P,X,Y).
:- edge(E,N,_,M), hold(N,P,X,Y), not delg(E,P,X,Y), not hold(M,P,X,Y).
:- edge(E,N,_,M), hold(M,P,X,Y), not addg(E,P,X,Y), not hold(N,P,X,Y).
:- edge(E,N,_,M), hold(M,P,X,Y), not addg(E,P,X,Y), delg(E,P,X,Y).

#show hold/4.
#show sval/3.
#show asgp/3.
