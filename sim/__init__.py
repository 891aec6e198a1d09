"""The pybullet simulator: a tabletop robot that improvised tools are tried on.

sim/ knows nothing of py_trees or zenoh; drivers wrap it. One concept per module:

- ``sim.world``      the workspace: table, Franka Panda, camera, SCiO probe point, save/reset
- ``sim.materials``  physical properties per material (``materials.toml``)
- ``sim.catalogue``  household objects declared as data (``objects.toml``)
- ``sim.pieces``     convex primitives (box, cylinder, capsule, sphere) in an object frame
- ``sim.builders``   one builder per procedural kind: a spec's dims laid out as pieces
- ``sim.geometry``   an object's pieces, anchors and mass properties (``build_geometry``)
- ``sim.bodies``     the pybullet body of an object (``create_body``) and ``SimObject``
- ``sim.camera``     the RGB-D camera (metric depth, pinhole intrinsics, pose)
- ``sim.scio``       the SCiO spectrometer simulated from real scans of each material
- ``sim.scenes``     scene generation and the named demo scenes (``scenes.toml``)
- ``sim.arm``, ``sim.actions``, ``sim.fixtures``, ``sim.validate``: arm primitives,
  attachments, action trajectories and the fixtures that judge success by physics
"""
