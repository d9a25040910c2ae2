"""roboaux-lab: DDPG with robotic auxiliary losses, studies, a run store and the thesis' figures."""

__version__ = "0.1.0"
