"""The URDF against the model: links, joints, Table 2 masses and inertias, the IMU offset.

Loaded with yourdfpy (an independent URDF parser) and with this package's own kinematics
(urdf_model), and compared with balancebot_sim's scenario parameters and sensor model.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
import yourdfpy
from balancebot_sim.scenario import load_scenario

from balancebot_description import urdf_model


@pytest.fixture(scope='module')
def robot():
    return yourdfpy.URDF.load(str(urdf_model.urdf_path()), load_meshes=False,
                              build_collision_scene_graph=False)


@pytest.fixture(scope='module')
def scenario():
    return load_scenario('case1')


def _mass(robot, link):
    return float(robot.link_map[link].inertial.mass)


def _inertia(robot, link):
    return np.asarray(robot.link_map[link].inertial.inertia, dtype=float)


def _origin(robot, name):
    return np.asarray(robot.joint_map[name].origin, dtype=float)


def test_links_and_joints(robot):
    assert set(robot.link_map) == {'base_link', 'chassis_link', 'body_link', 'imu_link',
                                   'left_wheel_link', 'right_wheel_link'}
    assert robot.base_link == 'base_link'
    types = {name: j.type for name, j in robot.joint_map.items()}
    assert types == {'chassis_joint': 'fixed', 'body_joint': 'fixed', 'imu_joint': 'fixed',
                     'left_wheel_joint': 'continuous', 'right_wheel_joint': 'continuous'}


def test_wheel_joint_names_match_the_plant_and_the_controllers(robot):
    from balancebot_sim.plant_node import WHEEL_JOINTS

    moving = [n for n, j in robot.joint_map.items() if j.type == 'continuous']
    assert sorted(moving) == sorted(WHEEL_JOINTS)
    for name in WHEEL_JOINTS:
        np.testing.assert_allclose(robot.joint_map[name].axis, [0.0, 1.0, 0.0])


@pytest.mark.parametrize('case', ['case1', 'case2', 'experiment'])
def test_masses_and_inertias_are_the_scenario_plant(robot, case):
    plant = load_scenario(case).plant
    assert _mass(robot, 'body_link') == pytest.approx(plant.body_mass_kg, abs=1e-12)
    assert _mass(robot, 'chassis_link') == pytest.approx(plant.chassis_mass_kg, abs=1e-12)
    for wheel in ('left_wheel_link', 'right_wheel_link'):
        assert _mass(robot, wheel) == pytest.approx(plant.wheel_mass_kg, abs=1e-12)
        inertia = _inertia(robot, wheel)
        assert inertia[1, 1] == pytest.approx(plant.wheel_inertia, abs=1e-15)  # J_w = 8e-5
        # Thin disc: the diameters carry half the axial moment.
        assert inertia[0, 0] == pytest.approx(0.5 * plant.wheel_inertia, abs=1e-15)
    body = _inertia(robot, 'body_link')
    assert body[1, 1] == pytest.approx(plant.body_inertia_com_kgm2, abs=1e-15)
    # Parallel axis: the body's pitch inertia about the axle is Table 2's J_p = M_p l^2.
    l_m = _origin(robot, 'body_joint')[2, 3]
    assert l_m == pytest.approx(plant.com_distance_m, abs=1e-12)
    j_p = body[1, 1] + _mass(robot, 'body_link') * l_m**2
    assert j_p == pytest.approx(plant.body_mass_kg * plant.com_distance_m**2, abs=1e-12)
    assert j_p == pytest.approx(0.0325, abs=1e-12)
    total = sum(_mass(robot, link) for link in robot.link_map
                if robot.link_map[link].inertial is not None)
    assert total == pytest.approx(plant.body_mass_kg + plant.chassis_mass_kg
                                  + 2 * plant.wheel_mass_kg, abs=1e-12)


def test_wheels_sit_at_half_the_wheel_base_and_have_the_wheel_radius(robot, scenario):
    plant = scenario.plant
    left = _origin(robot, 'left_wheel_joint')[:3, 3]
    right = _origin(robot, 'right_wheel_joint')[:3, 3]
    np.testing.assert_allclose(left, [0.0, plant.wheel_base_m / 2, 0.0], atol=1e-12)
    np.testing.assert_allclose(right, [0.0, -plant.wheel_base_m / 2, 0.0], atol=1e-12)
    for link in ('left_wheel_link', 'right_wheel_link'):
        radius = robot.link_map[link].visuals[0].geometry.cylinder.radius
        assert radius == pytest.approx(plant.wheel_radius_m, abs=1e-12)


def test_imu_offset_is_the_sensor_model_height(robot, scenario):
    """The IMU sits where balancebot_sim's sensor model puts it: imu_height_m along body z."""
    from balancebot_sim.sensors import specific_force_body

    origin = _origin(robot, 'imu_joint')
    h = scenario.sensors.imu_height_m
    np.testing.assert_allclose(origin[:3, 3], [0.0, 0.0, h], atol=1e-12)
    np.testing.assert_allclose(origin[:3, :3], np.eye(3), atol=1e-12)   # axes = body axes
    # The sensor model's lever arm is that height: a pure pitch acceleration about the axle
    # gives the tangential specific force h * theta_ddot at the IMU.
    fx, _, _ = specific_force_body(0.0, 0.0, 0.0, 2.0, height_m=h, gravity_mps2=0.0)
    assert fx == pytest.approx(origin[2, 3] * 2.0, abs=1e-12)


def test_own_kinematics_agree_with_yourdfpy(robot):
    """urdf_model.joint_transform == yourdfpy's forward kinematics, wheels turned."""
    joints = urdf_model.parse_joints(urdf_model.read_urdf())
    angles = {'left_wheel_joint': 0.7, 'right_wheel_joint': -2.1}
    robot.update_cfg(angles)
    for joint in joints:
        xyz, q = urdf_model.joint_transform(joint, angles.get(joint.name, 0.0))
        expected = robot.get_transform(joint.child, joint.parent)
        x, y, z, w = q
        rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        np.testing.assert_allclose(rot, expected[:3, :3], atol=1e-12, err_msg=joint.name)
        np.testing.assert_allclose(xyz, expected[:3, 3], atol=1e-12, err_msg=joint.name)


def test_wheel_joint_positive_rotation_rolls_forward():
    """+y rotation of the wheel moves its contact point backwards: the robot rolls to +x."""
    joint = next(j for j in urdf_model.parse_joints(urdf_model.read_urdf())
                 if j.name == 'left_wheel_joint')
    _, (qx, qy, qz, qw) = urdf_model.joint_transform(joint, 0.1)
    # Contact point (0, 0, -r) of the wheel frame, in the parent frame: x = -r sin(angle) < 0.
    x_contact = -0.04 * (2 * (qx * qz + qy * qw))
    assert x_contact == pytest.approx(-0.04 * math.sin(0.1), abs=1e-12)


def test_urdf_errors_name_the_problem(tmp_path):
    with pytest.raises(urdf_model.UrdfError, match='not well-formed'):
        urdf_model.parse_joints('<robot><joint')
    with pytest.raises(urdf_model.UrdfError, match=r'joint j.*xyz=\"1 2\"'):
        urdf_model.parse_joints('<robot><joint name="j" type="fixed"><parent link="a"/>'
                                '<child link="b"/><origin xyz="1 2"/></joint></robot>')
    with pytest.raises(urdf_model.UrdfError, match='lacks a name, parent or child'):
        urdf_model.parse_joints('<robot><joint name="j"/></robot>')
    with pytest.raises(urdf_model.UrdfError, match='cannot read URDF'):
        urdf_model.read_urdf(tmp_path / 'absent.urdf')
    joint = urdf_model.Joint('p', 'prismatic', 'a', 'b')
    with pytest.raises(urdf_model.UrdfError, match='prismatic'):
        urdf_model.joint_transform(joint, 0.0)


def test_core_imports_without_rclpy():
    code = "import sys; sys.modules['rclpy'] = None; import balancebot_description.urdf_model"
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            check=False, timeout=60)
    assert result.returncode == 0, result.stderr


def test_rviz_config_shows_the_description_and_the_odometry():
    import yaml

    config = yaml.safe_load((urdf_model.share_dir() / 'config' / 'balancebot.rviz').read_text())
    manager = config['Visualization Manager']
    assert manager['Global Options']['Fixed Frame'] == 'odom'
    displays = {d['Class']: d for d in manager['Displays']}
    model = displays['rviz_default_plugins/RobotModel']
    assert model['Description Source'] == 'Topic'
    assert model['Description Topic']['Value'] == '/robot_description'
    assert model['Description Topic']['Durability Policy'] == 'Transient Local'
    odom = [d for d in manager['Displays'] if d['Class'] == 'rviz_default_plugins/Odometry']
    assert [d['Topic']['Value'] for d in odom] == ['/odom', '/plant/ground_truth']
    assert 'rviz_default_plugins/TF' in displays
