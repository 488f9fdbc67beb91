"""Hand models behind one contract (`HandModel`): MANO from the user's file, more to come."""
from .base import HAND_FACES, HAND_VERTICES, MANO_TO_OPENPOSE, HandModel, HandOutput, cap_boundary
from .mano import MANO, MANO_ENV, load_mano_file

__all__ = [
    "HAND_FACES",
    "HAND_VERTICES",
    "MANO",
    "MANO_ENV",
    "MANO_TO_OPENPOSE",
    "HandModel",
    "HandOutput",
    "cap_boundary",
    "load_mano_file",
]
