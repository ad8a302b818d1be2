% geometric.lp -- valuations are a function of the observed geometry (open-world learner).
%
% Input facts: fsig(N,X,Y,S) -- in node N the objects X, Y (0 pads: (X,0) one object, (0,0)
% none) stand in the observed relation S (what rests directly on what, whether anything
% rests on them, their kinds; from the poses, signature.py); ssig(X,Y,S) -- their static
% relation S (kinds, same object, which is larger).
% An atom's truth depends only on its objects' relation: the same relation, the same truth,
% in every node. Without this, open world, a node's valuation is tied to nothing but the
% edges that touch it.
fsig(S) :- fsig(_,_,_,S).
{ gval(P,S) } :- fluent(P), fsig(S).
:- hold(N,P,X,Y), fsig(N,X,Y,S), not gval(P,S).
:- fluent(P), gatom(P,X,Y), fsig(N,X,Y,S), gval(P,S), not hold(N,P,X,Y).
ssig(S) :- ssig(_,_,S).
{ gsval(P,S) } :- static(P), ssig(S).
:- sval(P,X,Y), ssig(X,Y,S), not gsval(P,S).
:- static(P), gatom(P,X,Y), ssig(X,Y,S), gsval(P,S), not sval(P,X,Y).
