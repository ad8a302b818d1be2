% canonical.lp -- the verifier's choice among valuations: as few true atoms as possible.
#minimize { 1,N,P,X,Y : hold(N,P,X,Y) ; 1,P,X,Y : sval(P,X,Y) }.
