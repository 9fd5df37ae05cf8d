"""The guard's violation bits, defined once here: core.motion.guard.Violation is built from them, the compiled
guard kernel (core.kernels.guard_check_one) reads them as compile-time constants, and test_guard checks them
against the interface (CheckPose.srv's VIOLATION_* constants). A module of its own so that reading them loads no
compiler."""

from __future__ import annotations

VIOLATION_INVALID = 1
VIOLATION_STROKE_MIN = 2
VIOLATION_STROKE_MAX = 4
VIOLATION_BASE_JOINT_ANGLE = 8
VIOLATION_PLATFORM_JOINT_ANGLE = 16
VIOLATION_LEG_INTERFERENCE = 32
VIOLATION_SINGULARITY = 64
VIOLATION_ENVELOPE = 128
