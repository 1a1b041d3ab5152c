//! (to be written: the store)
