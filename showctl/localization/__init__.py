"""Where poses and their timestamps come from, and how a late pose is brought to the tick."""

from showctl.localization.predict import predict_poses

__all__ = ["predict_poses"]
