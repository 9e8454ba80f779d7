"""Perception: parts with known geometry, a simulated fixed lidar, file loaders, preprocessing,
normals and the scan report.

    cloud = scan(problem)                 # Cloud in world, normals toward the sensor
    part = make_part(problem.scene.part)  # exact geometry of a known part
    meshes = scene_meshes(problem)        # {"ground", "table", "part"} world meshes
"""

from paintopt.scan.parts import Part, make_part, scene_meshes


def scan(problem, *, rng=None, part=None, truth=True):
    """Run perception for a problem; see :func:`paintopt.scan.pipeline.scan`."""
    from paintopt.scan.pipeline import scan as _scan

    return _scan(problem, rng=rng, part=part, truth=truth)


def add_truth_metrics(cloud, problem, *, part=None, scene=None):
    """The cloud with truth metrics against the known part; see :func:`paintopt.scan.pipeline.add_truth_metrics`."""
    from paintopt.scan.pipeline import add_truth_metrics as _add

    return _add(cloud, problem, part=part, scene=scene)


__all__ = ["Part", "add_truth_metrics", "make_part", "scan", "scene_meshes"]
