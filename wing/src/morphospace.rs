//! (to be written: see lib.rs for what this module is for)
