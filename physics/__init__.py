"""Physics layer: parametric robot, scene, batched MuJoCo-Warp simulation and the env.

Imports none of the other layers (learning, design, eval, cli).
"""
