"""Collision checking with python-fcl: the robot's collision primitives against the scene.

    world = CollisionWorld.from_problem(robot, problem, cloud)
    g, dg = world.constraint(q)      # g = distance - required >= 0 is feasible; dg (P, nq)
"""

from paintopt.collision.geometry import Obstacle, heightmap_mesh
from paintopt.collision.world import CollisionWorld, PairDistances, scene_obstacles

__all__ = ["CollisionWorld", "Obstacle", "PairDistances", "heightmap_mesh", "scene_obstacles"]
