"""Where both viewers' 3D views look from at first: the side of the workspace facing the arm,
slightly above the table (Base frame, metres)."""

EYE_POSITION = (0.55, 1.05, 0.2)
EYE_TARGET = (0.0, 0.35, -0.33)
