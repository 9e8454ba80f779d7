"""Perception: parts with known geometry, a simulated fixed lidar, file loaders, preprocessing,
normals and the scan report.

    cloud = scan(problem)                 # Cloud in world, normals toward the sensor
    part = make_part(problem.scene.part)  # exact geometry of a known part
    meshes = scene_meshes(problem)        # {"ground", "table", "part"} world meshes
"""

from paintopt.scan.parts import Part, make_part, scene_meshes


def scan(problem, *, rng=None, part=None):
    """Run perception for a problem; see :func:`paintopt.scan.pipeline.scan`."""
    from paintopt.scan.pipeline import scan as _scan

    return _scan(problem, rng=rng, part=part)


__all__ = ["Part", "make_part", "scan", "scene_meshes"]
