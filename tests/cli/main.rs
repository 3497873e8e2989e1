//! End-to-end tests: the `bindsim` binary driven as a user drives it, in temporary folders. One
//! test binary, a module per command, so every test runs in parallel with every other.

mod damaged;
mod evaluate;
mod export;
mod faults;
mod flags;
mod fuzz;
mod generate;
mod inspect;
mod interrupted;
mod limits;
mod metrics;
mod model;
mod paths;
mod readme;
mod reproduce;
mod slam;
mod support;
mod worlds;
