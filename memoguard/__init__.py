"""MemoGuard: validate a retrieved episodic memory's execution contract before reusing it.

The supervisory runtime is pure Python + numpy + networkx. It never imports a physics engine or a
recorder, so the same policies run unchanged over the graph world and the MuJoCo world.
"""

__version__ = "0.2.0"
