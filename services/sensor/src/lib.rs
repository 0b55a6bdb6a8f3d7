//! Laser sensor service (placeholder crate doc, completed below).
pub mod scip;
