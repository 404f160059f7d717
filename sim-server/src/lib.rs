//! CoBEV-Sim (being built).
