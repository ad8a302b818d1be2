% schema.lp -- the choice of a STRIPS domain (learner only).
%
% Constants (hyperparameters, set by the driver):
%   nf  number of fluent predicates      ns  number of static predicates
%   ka  maximum action arity              pa  maximum predicate arity (0..2)
% Input facts: label(L) for every edge label.
% Output: arity(P,A), fluent(P)/static(P), larity(L,A), pre/add/del(L,P,I,J), neq(L,I,J).
% An atom template (P,I,J) applies predicate P to action parameters I and J
% (1-based; 0 pads unused argument places: (0,0) nullary, (I,0) unary).

pred(1..nf+ns).
fluent(P) :- pred(P), P <= nf.
static(P) :- pred(P), P > nf.
1 { arity(P,0..pa) } 1 :- pred(P).

% A nullary static is constant: it would either be useless or disable its actions.
:- static(P), arity(P,0).

% Predicates of the same kind are interchangeable: order them by arity.
:- fluent(P), fluent(P+1), arity(P,A), arity(P+1,B), A > B.
:- static(P), static(P+1), arity(P,A), arity(P+1,B), A > B.

% One action schema per label, with at most ka parameters.
1 { larity(L,0..ka) } 1 :- label(L).
param(L,I) :- larity(L,A), I = 1..A.

targs(L,P,0,0) :- label(L), arity(P,0).
targs(L,P,I,0) :- arity(P,1), param(L,I).
targs(L,P,I,J) :- arity(P,2), param(L,I), param(L,J).

% Positive preconditions; add and delete effects on fluents only.
{ pre(L,P,I,J) } :- targs(L,P,I,J).
{ add(L,P,I,J) ; del(L,P,I,J) } 1 :- targs(L,P,I,J), fluent(P).
% Effects change what they touch: an add is not required true, a delete is.
:- add(L,P,I,J), pre(L,P,I,J).
:- del(L,P,I,J), not pre(L,P,I,J).
% Optional inequality constraints between parameters.
{ neq(L,I,J) } :- param(L,I), param(L,J), I < J.

% Every action changes something, every predicate is used, every parameter is tested.
effect(L) :- add(L,_,_,_).
effect(L) :- del(L,_,_,_).
:- label(L), not effect(L).
used(P) :- pre(_,P,_,_).
used(P) :- add(_,P,_,_).
used(P) :- del(_,P,_,_).
:- pred(P), not used(P).
tested(L,I) :- pre(L,_,I,_), I > 0.
tested(L,J) :- pre(L,_,_,J), J > 0.
:- param(L,I), not tested(L,I).

% A fluent precondition that only ever tests atoms true in every node is a static test
% in disguise: each one must test a changing atom on some edge.
everywhere(P,X,Y) :- fluent(P), gatom(P,X,Y), hold(N,P,X,Y) : node(N).
dynamic(L,P,I,J) :- pre(L,P,I,J), fluent(P), edge(E,_,L,_), asgp(E,I,X), asgp(E,J,Y),
                    not everywhere(P,X,Y).
:- pre(L,P,I,J), fluent(P), not dynamic(L,P,I,J).
% A static predicate true everywhere or nowhere says nothing.
strue(P) :- sval(P,_,_).
sfalse(P) :- static(P), gatom(P,X,Y), not sval(P,X,Y).
:- static(P), not strue(P).
:- static(P), not sfalse(P).

% Simplest model first: low predicate arities, then few parameters, then few atoms.
#minimize { A+1@3,P : arity(P,A) }.
#minimize { 1@2,L,I : param(L,I) }.
#minimize { 1@1,L,P,I,J,pre : pre(L,P,I,J) ;
            1@1,L,P,I,J,add : add(L,P,I,J) ;
            1@1,L,P,I,J,del : del(L,P,I,J) ;
            1@1,L,I,J,neq : neq(L,I,J) }.
% Among equally simple models, prefer static tests to inequalities (no extra PDDL facts).
#minimize { 1@0,L,I,J : neq(L,I,J) }.

#show arity/2.
#show fluent/1.
#show static/1.
#show larity/2.
#show pre/4.
#show add/4.
#show del/4.
#show neq/3.
