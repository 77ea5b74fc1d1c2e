"""Scene assembly, the NED convention and MuJoCo's health."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from medusa_sim.vehicle import frames
from medusa_sim.vehicle.currents import ConstantCurrent
from medusa_sim.vehicle.plant import MujocoPlant
from medusa_sim.vehicle.scene import SCENE_XML, VehicleSpec, build_scene


def _specs(n):
    return [VehicleSpec(f"auv{k}", role="auv", depth_m=2.0 + k, start_pose=(5.0 * k, -3.0 * k, 0.3 * k))
            if k % 2 else VehicleSpec(f"asv{k}", start_pose=(5.0 * k, 2.0, -0.2 * k))
            for k in range(n)]


@pytest.mark.parametrize("n", range(1, 9))
def test_n_vehicles_assemble_with_unique_names(n):
    """N = 1..8: 3 joints and 2 thrusters per vehicle, every element name unique and prefixed."""
    scene = build_scene(_specs(n))
    m = scene.model
    assert m.njnt == 3 * n and m.nu == 2 * n and m.nv == 3 * n
    for obj, count in ((mujoco.mjtObj.mjOBJ_BODY, m.nbody), (mujoco.mjtObj.mjOBJ_GEOM, m.ngeom),
                       (mujoco.mjtObj.mjOBJ_SITE, m.nsite), (mujoco.mjtObj.mjOBJ_SENSOR, m.nsensor),
                       (mujoco.mjtObj.mjOBJ_JOINT, m.njnt), (mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu)):
        names = [mujoco.mj_id2name(m, obj, i) for i in range(count)]
        named = [x for x in names if x]
        assert len(named) == len(set(named))
    for spec in scene.specs:
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{spec.name}/psi") >= 0


def test_geometry_gives_mass_and_iz():
    """17 kg, and I_z of two 8.5 kg solid cylinders (r 0.075 m, L 1.035 m) about a transverse
    axis through their centres: 2 * 8.5 (3 r^2 + L^2) / 12 = 1.5415 kg m^2."""
    rigid = build_scene(_specs(1)).params[0].rigid
    assert rigid.mass_kg == pytest.approx(17.0)
    assert rigid.iz_kgm2 == pytest.approx(2 * 8.5 * (3 * 0.075**2 + 1.035**2) / 12, rel=1e-9)
    assert rigid.thruster_arm_m == pytest.approx(0.15) and rigid.thruster_x_m == pytest.approx(-0.25)


def test_joint_coordinates_are_ned():
    """The hull's MuJoCo world pose equals the NED state converted by frames, AUVs below the
    surface, and the body x axis points along psi from North."""
    scene = build_scene(_specs(4))
    plant = MujocoPlant(scene)
    pose = np.array([[3.0, 4.0, 0.4], [-2.0, 7.0, 2.0], [1.0, -5.0, -1.2], [0.0, 0.0, 3.0]])
    plant.set_state(pose, np.zeros((4, 3)))
    for k, spec in enumerate(scene.specs):
        body = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_BODY, f"{spec.name}/hull")
        ned = frames.world_to_ned(plant.data.xpos[body])
        np.testing.assert_allclose(ned, [pose[k, 0], pose[k, 1], spec.depth_m], atol=1e-12)
        psi = frames.heading_from_world_xmat(plant.data.xmat[body])
        assert math.isclose(psi, math.remainder(pose[k, 2], 2 * math.pi), abs_tol=1e-12)


def test_velocimeter_reads_body_velocity_in_ned_body_frame():
    """The DVL site's velocimeter (FLU) converted by frames equals the plant's (u, v)."""
    scene = build_scene(_specs(1))
    plant = MujocoPlant(scene)
    plant.set_state(np.array([[0.0, 0.0, 0.7]]), np.array([[0.8, -0.2, 0.1]]))
    sid = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_SENSOR, "asv0/dvl_velocity")
    adr = scene.model.sensor_adr[sid]
    frd = frames.flu_to_frd(plant.data.sensordata[adr:adr + 3])
    np.testing.assert_allclose(frd[:2], [0.8, -0.2], atol=1e-12)


def test_no_mujoco_warnings_in_any_scene():
    """Scenes of 1..8 vehicles run 30 s of thrust in a current without a single MuJoCo warning,
    and scene.xml alone compiles and steps cleanly too."""
    for n in (1, 3, 8):
        plant = MujocoPlant(build_scene(_specs(n)), current=ConstantCurrent.from_degrees(0.3, 120))
        plant.command_percent(np.tile([[60.0, 40.0]], (n, 1)))
        plant.run_until(30.0)
        assert all(w.number == 0 for w in plant.data.warning)
    model = mujoco.MjModel.from_xml_path(str(SCENE_XML))
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, 100)
    assert all(w.number == 0 for w in data.warning)


def test_a_scene_without_its_drawing_geoms_has_the_same_dynamics():
    """build_scene(drawn=False) drops the geoms of zero mass (bow caps, frame, ducts): the
    compiled masses, inertias, their frames, the armature, the sites and the thrusters are the
    same numbers, so the same trajectories."""
    specs = [VehicleSpec(f"w{k}", "auv", 0.5, (1.0, -2.0, 0.3), mass_kg=20.0) for k in range(3)]
    drawn, bare = build_scene(specs).model, build_scene(specs, drawn=False).model
    assert bare.ngeom == drawn.ngeom - 7 * len(specs)
    for field in ("body_mass", "body_inertia", "body_ipos", "body_iquat", "body_subtreemass", "dof_armature",
                  "dof_invweight0", "site_pos", "site_quat", "actuator_gainprm", "actuator_dynprm", "actuator_acc0",
                  "qpos0", "key_qpos", "key_qvel"):
        assert getattr(bare, field).tobytes() == getattr(drawn, field).tobytes(), field
