% specific.lp -- the most specific preconditions (open-world learner).
%
% A parameter atom true before every demonstrated edge of a label is a precondition of its
% action: the learned action is applicable only where the demonstrations show it was, as in
% safe action-model learning (Stern & Juba, IJCAI 2017), instead of wherever nothing
% contradicts it.
notalways(L,P,I,J) :- targs(L,P,I,J), fluent(P), edge(E,N,L,_), asgp(E,I,X), asgp(E,J,Y),
                      not hold(N,P,X,Y).
notalways(L,P,I,J) :- targs(L,P,I,J), static(P), edge(E,N,L,_), asgp(E,I,X), asgp(E,J,Y),
                      not sval(P,X,Y).
:- targs(L,P,I,J), not notalways(L,P,I,J), not pre(L,P,I,J).
