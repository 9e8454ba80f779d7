"""Collision checking with python-fcl: the robot's collision primitives against the scene.

    world = CollisionWorld.from_problem(robot, problem, cloud)
    d = world.distances(q)           # PairDistances: names, distance, required, witness points
    g, dg = world.constraint(q)      # g = distance - required >= 0 is feasible; dg (P, nq)
"""

from paintopt.collision.geometry import ConvexPieces, HeightGrid, Obstacle, convex_pieces, height_grid, heightmap_mesh
from paintopt.collision.world import CollisionWorld, PairDistances, scene_obstacles

__all__ = [
    "CollisionWorld",
    "ConvexPieces",
    "HeightGrid",
    "Obstacle",
    "PairDistances",
    "convex_pieces",
    "height_grid",
    "heightmap_mesh",
    "scene_obstacles",
]
