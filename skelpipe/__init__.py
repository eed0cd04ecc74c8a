"""skelpipe: robot bags and human videos -> LeRobot v3 datasets of 2.5-D hand keypoints and skeleton overlays."""

__version__ = "0.1.0"
