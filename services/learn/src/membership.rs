//! Haptic learning: work in progress (see docs/learning.md).
