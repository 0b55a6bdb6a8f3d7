//! placeholder
pub mod astar;
pub mod cspace;
pub mod harmonic;
pub mod path;
pub mod synthetic;
pub mod planner;
pub mod render;
