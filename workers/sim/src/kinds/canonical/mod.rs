//! Seed 004 part B (`canonical`): the scripted teleoperator and the reach-and-grasp trials.

pub mod reach_grasp;
pub mod teleop;
