//! Seed 004 part A and seed 000's vision (`vision`): aspect images and their recognition,
//! prism grasps from every yaw, the orientation learner and its drawings.

pub mod aspect;
pub mod aspect_trial;
pub mod orientation_draw;
pub mod policy_grasp;
pub mod view_grasps;
