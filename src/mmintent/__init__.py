"""mmintent: multi-modal intent classification for assistive robots.

A spoken command (as text) plus the scene the robot perceives go in; the intent, one of the
16 pick-and-place action sequences, and the concrete plan to execute come out.
"""

__version__ = "0.1.0"
