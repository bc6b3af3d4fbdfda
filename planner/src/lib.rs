//! The RoDyMan dough planner (chapter 9.5 and 9.6): the transition LUT, dough states and their
//! cost, kernel interpolation of transitions, action search, the replanning monitor and the
//! rolling-pin path. It sits between perception (DoughState in) and rt_control (ToolPath out).

pub mod cost;
pub mod interp;
pub mod lut;
pub mod monitor;
pub mod pinpath;
pub mod search;
#[cfg(any(test, feature = "test-fixture"))]
pub mod standin;
pub mod state;
