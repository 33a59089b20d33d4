"""The wearer: body schema, bodies/*.yaml loading, Pinocchio human arms, visual field V, placements.

Paper, Methods "SRL Workspace Calculation" (human model, joint limits, V) and
Results "Reconfiguration Strategy" (attachment sites p1-p4). See docs/bodies.md.
"""

from srlplan.body.kinematics import (
    JOINTS,
    SIDES,
    arm_joint_limits,
    hand_frame_name,
    hand_positions,
    human_model,
    joint_name,
    sample_hand_points,
)
from srlplan.body.load import load_body, load_body_file
from srlplan.body.schema import (
    PAPER_PLACEMENTS,
    BodySpec,
    ConeField,
    Dimensions,
    HalfSpaceField,
    JointLimitsDeg,
    Placement,
    Source,
)
from srlplan.body.vision import in_visual_field

__all__ = [
    "JOINTS", "SIDES", "PAPER_PLACEMENTS",
    "BodySpec", "Dimensions", "JointLimitsDeg", "Placement", "Source", "HalfSpaceField", "ConeField",
    "load_body", "load_body_file",
    "arm_joint_limits", "human_model", "hand_positions", "sample_hand_points",
    "joint_name", "hand_frame_name",
    "in_visual_field", "body_mesh", "body_parts",
]


def __getattr__(name):
    if name in ("body_mesh", "body_parts"):
        # lazy: start-up time: trimesh (imported by .mesh, ~1 s) only when a mesh is asked for
        from srlplan.body import mesh

        return getattr(mesh, name)
    raise AttributeError(f"module 'srlplan.body' has no attribute {name!r}")
