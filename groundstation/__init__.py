"""hookgrasp ground station: predict, plan, track and certify hook-based aerial grasping.

The method is Antal, Péni and Tóth, "Hook-Based Aerial Payload Grasping from a Moving
Platform"; equation numbers in docstrings refer to that paper.
"""

__version__ = "0.1.0"
