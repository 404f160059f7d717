//! MATE agent (being built).
