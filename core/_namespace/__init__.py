"""ConTrack toolkit: human hand-object motion to bimanual xArm7 + XHAND1 robot motion."""

__version__ = "0.1.0"
