# noether's test surface (noether_tpp/test/meshes/wavy_mesh_with_hole.ply): a wavy sheet with a
# hole, 10.5 x 10.5 x 4.05 model units, scaled to 0.37 m square.
name: real_noether_wavy
description: Wavy sheet with a hole (noether's planner test mesh), 0.37 m square.
scene:
  part:
    kind: mesh
    file: ../../../shared/data/noether_wavy_mesh_with_hole.ply
    scale: 0.035
    pose: {xyz: [0.45, 0.0, 0.3]}
  sensor: {position: [0.45, -0.6, 1.0], look_at: [0.45, 0.0, 0.36]}
