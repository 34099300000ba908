"""
The ROS-free core: planning, MPC, control, the fake arm and the run metrics.

The public classes are importable from here (``from sclerp_mpc_ros.core import TwistMpc``);
each is imported on first use (PEP 562), so ``import sclerp_mpc_ros.core.params`` stays as
cheap as that module. Every refusal of bad input is a :class:`SclerpMpcError`.
"""
from __future__ import annotations

import importlib

_HOMES = {
    'errors': ('SclerpMpcError',),
    'parameter_schema': ('ParameterError', 'ParameterSpec'),
    'keypoints': ('Keypoint', 'KeypointError', 'KeypointList'),
    'feasibility': ('InfeasiblePathError', 'JointPath'),
    'workspace': ('UnreachableError',),
    'timing': ('Timing', 'TimingError', 'TimingLimits'),
    'kinematics': ('ArmKinematics',),
    'joint_limits': ('JointLimits',),
    'joint_shaper': ('JointVelocityShaper',),
    'redundancy': ('NullSpaceTerm', 'RedundancyConfig'),
    'controller_types': ('ControllerConfig', 'ControllerOutput', 'ControllerStatus'),
    'controller': ('KinematicController',),
    'collision': ('ArmCollision',),
    'mpc': ('MotionState', 'MpcConfig', 'MpcResult', 'MpcStatus', 'TwistMpc'),
    'tracker': ('MpcTracker',),
    'supervisor': ('Mode', 'Severity', 'StopAction', 'Supervisor'),
    'desired_motion': ('MotionSegment',),
    'sclerp': ('PlannerConfig', 'SampledPath'),
    'screw_path': ('GeometricPath', 'PathSettings'),
    'planning': ('Plan',),
    'fake_arm': ('FakeArmConfig', 'FakePanda', 'ReflexReason'),
    'metrics': ('RunData',),
    'simulation': ('SimulationResult',),
}
_MODULE_OF = {name: module for module, names in _HOMES.items() for name in names}

__all__ = sorted(_MODULE_OF)


def __getattr__(name: str):
    """Import the module that defines public ``name`` and return it (PEP 562)."""
    module = _MODULE_OF.get(name)
    if module is None:  # a submodule (``from sclerp_mpc_ros.core import params``) or a typo
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    value = getattr(importlib.import_module(f'{__name__}.{module}'), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """List the public names next to the module's own."""
    return sorted({*globals(), *__all__})
