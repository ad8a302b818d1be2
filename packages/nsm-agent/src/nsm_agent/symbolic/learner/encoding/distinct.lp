% distinct.lp -- distinct nodes get distinct valuations.
differ(N,M) :- node(N), node(M), N < M, hold(N,P,X,Y), not hold(M,P,X,Y).
differ(N,M) :- node(N), node(M), N < M, hold(M,P,X,Y), not hold(N,P,X,Y).
:- node(N), node(M), N < M, not differ(N,M).
