//! Tests of the equilibrium solver.

mod held;
mod region;
mod solver;
