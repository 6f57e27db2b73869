"""The simulators an env can step (imports nothing: the CLI reads them at start-up).

  warp             MuJoCo-Warp, the batched training simulator (physics.sim._Shard)
  mujoco           native C MuJoCo with a deployment-grade solver and a ray-cast height scan
                   (physics.native): sim2sim
  mujoco-analytic  the same native physics with the batched engine's analytic height scan
                   (the perception swap: which of physics or perception a sim2sim drop comes from)
"""

ENGINES = ("warp", "mujoco", "mujoco-analytic")
