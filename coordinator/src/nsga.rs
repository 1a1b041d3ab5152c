//! (to be written: the NSGA-II engine)
