"""One world = robot at its design + scene placed for its terrain, compiled by native MuJoCo.

A design is a leg-scale vector xi (4,) (physics.robot.morph), or, in a world with
`WorldSpec.modular` set, the flat genes (6N,) [front, hind] of modular legs (physics.modular):
`design_dim` says which, and every world of one batch has the same kind and N (same topology).

The batched simulation takes its per-world Model fields from exactly this compile, so every
derived quantity (subtree mass, invweight0, aabb, rbound, diagonalised inertia) is what native
MuJoCo computes for that design alone: the reference the tests compare against.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from pathlib import Path

from physics.mjcf import SimOptions, robot_spec, to_urdf_xml
from physics.modular import ModularConfig, default_genes, modular_spec
from physics.robot import DesignError, Quadruped, morph, validate_xi
from physics.robots import RobotConfig
from physics.scene import SceneConfig, add_scene, max_rough_height, place

# Model fields that differ between designs or terrains (all start with '*' in mujoco_warp's
# types.Model, i.e. may carry one row per world).
PER_WORLD_FIELDS = (
    "body_pos",
    "body_quat",
    "body_ipos",
    "body_iquat",
    "body_mass",
    "body_subtreemass",
    "body_inertia",
    "body_invweight0",
    "dof_invweight0",
    "geom_size",
    "geom_pos",
    "geom_quat",
    "geom_aabb",
    "geom_rbound",
    "site_pos",
    "actuator_gainprm",
    "actuator_biasprm",
    "actuator_acc0",
    "geom_friction",
    "jnt_stiffness",  # modular legs' passive hinges: springs and dampers
    "dof_damping",
    "cam_poscom0",  # moves with the subtree CoM; read only by tracking cameras (the head camera is fixed)
)  # tests/test_modular_sim.py diffs every model array of two designs against this list


@dataclasses.dataclass(frozen=True)
class PhysicsParams:
    """Per-world physical randomisation on top of the design (identity by default)."""

    friction: float = 1.0  # multiplies every geom's sliding friction
    added_mass: float = 0.0  # kg on the base
    com_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, base CoM shift


@dataclasses.dataclass(frozen=True)
class WorldSpec:
    """What defines one world's model; picklable, sent to simulation workers."""

    robot: RobotConfig
    scene: SceneConfig
    options: SimOptions = SimOptions()
    modular: ModularConfig | None = None  # set: modular legs, designs are genes (6N,) instead of xi (4,)


def design_dim(world: WorldSpec) -> int:
    """Length of one world's design vector: 4 (xi) or 2 * 3N (modular genes, front then hind)."""
    return 4 if world.modular is None else 2 * 3 * world.modular.n_segments


def nominal_design(world: WorldSpec, nominal: Quadruped) -> np.ndarray:
    """(design_dim,) the base robot's design: xi = 1, or modular.default_genes flattened."""
    return np.ones(4) if world.modular is None else default_genes(nominal, world.modular).ravel()


def _with_base_physics(robot: Quadruped, physics: PhysicsParams) -> Quadruped:
    """The robot with the added mass and CoM offset on its base link (designs leave the base alone)."""
    base = robot.links[robot.names.base]
    base = dataclasses.replace(base, mass=base.mass + physics.added_mass, com=base.com + np.asarray(physics.com_offset))
    return dataclasses.replace(robot, links={**robot.links, robot.names.base: base})


def _robot_at(world: WorldSpec, nominal: Quadruped, design,
              physics: PhysicsParams = PhysicsParams()) -> mujoco.MjSpec:
    """MjSpec of the robot alone at `design` (xi (4,), or modular genes (6N,)) with the base's
    physical randomisation, no scene."""
    robot = _with_base_physics(nominal, physics)
    if world.modular is None:
        return robot_spec(morph(robot, design), world.robot, world.options)
    genes = np.asarray(design, dtype=float)
    if genes.size != design_dim(world):
        raise DesignError(f"a modular world's design is {design_dim(world)} genes (front, hind x "
                          f"{world.modular.n_segments} segments x (l, theta, k)), got shape {genes.shape}")
    return modular_spec(robot, world.robot, genes.reshape(2, -1), world.modular, world.options)


def world_spec(
    world: WorldSpec,
    nominal: Quadruped,
    xi,
    terrain: dict | None = None,
    physics: PhysicsParams = PhysicsParams(),
    hfield_data: bool = True,
) -> mujoco.MjSpec:
    """MjSpec of the robot at design xi (or modular genes, see design_dim) in the scene placed
    for `terrain` (a row).

    hfield_data=False skips the (shared, large) heightfield samples: the per-world fields do not
    depend on them, and the workers compile one model per world reset.
    """
    spec = _robot_at(world, nominal, xi, physics)
    add_scene(spec, world.scene, hfield_data=hfield_data)
    if terrain is not None:
        place(spec, world.scene, terrain)
    for geom in spec.geoms:
        geom.friction = [geom.friction[0] * physics.friction, geom.friction[1], geom.friction[2]]
    return spec


def world_model(world: WorldSpec, nominal: Quadruped, xi, terrain: dict | None = None,
                physics: PhysicsParams = PhysicsParams(), hfield_data: bool = True) -> mujoco.MjModel:
    """Native MuJoCo model of `world_spec` (the reference every batched world is taken from);
    xi: the world's design vector (design_dim)."""
    return world_spec(world, nominal, xi, terrain, physics, hfield_data).compile()


def per_world_fields(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    return {name: np.array(getattr(model, name)) for name in PER_WORLD_FIELDS}


def _actuated_qpos(model: mujoco.MjModel) -> np.ndarray:
    """(12,) qpos addresses of the motorised joints in actuator order, which robot_spec makes
    the canonical joint order (mjcf.ModelIndex.joint_qpos, found by name, is the same)."""
    return model.jnt_qposadr[model.actuator_trnid[:, 0]].copy()


def spawn_qpos(model: mujoco.MjModel, world: WorldSpec, terrain: dict | None, clearance: float = 0.01) -> np.ndarray:
    """qpos standing in the default pose with the lowest foot `clearance` above the ground
    (passive joints of modular legs at 0, their rest bend)."""
    data = mujoco.MjData(model)
    qpos = model.qpos0.copy()
    qpos[_actuated_qpos(model)] = np.tile(world.robot.default_pose, 4)
    qpos[2] = 0.0
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    feet = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, world.robot.names.legs[leg].foot) for leg in ("FL", "FR", "HL", "HR")]
    radius = max(float(model.geom_size[model.body_geomadr[b], 0]) for b in feet)
    lowest = float(data.xpos[feet, 2].min()) - radius
    rough = max_rough_height(world.scene, terrain) if terrain is not None else 0.0
    qpos[2] = -lowest + clearance + rough
    return qpos


def export(world: WorldSpec, nominal: Quadruped, xi, out: str | Path) -> Path:
    """Writes the robot morphed to xi as MJCF (.xml, with the world's scene) or URDF (.urdf)."""
    if world.modular is not None:
        raise DesignError("a modular robot exports with physics.modular.export_modular (MJCF only)")
    xi = validate_xi(xi)
    out = Path(out)
    if out.suffix == ".xml":
        spec = world_spec(world, nominal, xi)
        spec.compile()
        out.write_text(spec.to_xml())
    elif out.suffix == ".urdf":
        out.write_text(to_urdf_xml(morph(nominal, xi)))
    else:
        raise ValueError(f"--out must end in .xml (MJCF) or .urdf, got {out.name!r}")
    return out
