% symmetry.lp -- abstract objects are interchangeable: value precedence.
%
% Reading the edges' arguments in order (edge 0 parameter 1, 2, ..., edge 1 ...), object
% X > 1 may occur only after object X-1 has occurred. Every model can be renamed into
% one that satisfies this, so no model is lost. Only valid when every edge is free(E).
seen(X,E) :- asgp(E,I,X), I > 0.
seen(X,E) :- seen(X,E-1), edge(E,_,_,_).
before(E,I,X) :- asgp(E,J,X), J > 0, bval(_,I,_), J < I.
:- asgp(E,I,X), I > 0, X > 1, not seen(X-1,E-1), not before(E,I,X-1).
