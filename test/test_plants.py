# SPDX-License-Identifier: Apache-2.0
"""Plants from commonroad-vehicle-models: integration, antenna geometry, actuator limits."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from vehiclemodels.parameters_vehicle2 import parameters_vehicle2
from vehiclemodels.vehicle_dynamics_st import vehicle_dynamics_st

from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.params import resolve
from mpc_tracker.sim.plants import (
    CommonRoadPlant,
    make_plant,
    plant_from_values,
    plant_options_from,
    vehicle_parameters,
    vehicle_wheelbase,
)
from mpc_tracker.sim.simulation import Plant, PlantOptions

VEHICLE_2 = VehicleGeometry(2.5789128, 1.25, 0.4)


def antenna_of_cog(cog: np.ndarray, yaw: float, lr: float, a: float, b: float) -> np.ndarray:
    """Antenna position of a centre-of-gravity position, written out independently."""
    rear = cog - lr * np.array([math.cos(yaw), math.sin(yaw)])
    return rear + np.array([a * math.cos(yaw) - b * math.sin(yaw),
                            a * math.sin(yaw) + b * math.cos(yaw)])


def test_vehicle_2_is_the_bmw_with_its_wheelbase_and_steering_limits():
    p = vehicle_parameters(2)
    assert vehicle_wheelbase(2) == pytest.approx(2.58, abs=0.005)
    assert p.steering.max == pytest.approx(1.066) and p.steering.v_max == pytest.approx(0.4)
    with pytest.raises(ValueError, match="not one of"):
        vehicle_parameters(4)


def test_st_plant_agrees_with_the_library_integrated_by_scipy():
    """Servo and speed loop written out again, the library's ST model, solve_ivp at 1e-10."""
    tau_steer, tau_speed = 0.2, 0.5
    command = np.array([8.0, 0.15])  # m/s, rad
    options = PlantOptions(steering_time_constant=tau_steer, speed_time_constant=tau_speed)
    start = np.array([3.0, -2.0, 0.3])
    plant = CommonRoadPlant("st", 2, VEHICLE_2, start, options, initial_steering=-0.05,
                            initial_speed=5.0)
    p = parameters_vehicle2()
    x0 = plant.x.copy()
    assert plant.state == pytest.approx(start, abs=1e-12)

    def rhs(_t: float, x: np.ndarray) -> list[float]:
        steering_rate = float(np.clip((command[1] - x[2]) / tau_steer, -0.4, 0.4))
        acceleration = float(np.clip((command[0] - x[3] * math.cos(x[6])) / tau_speed,
                                     -p.longitudinal.a_max, p.longitudinal.a_max))
        return vehicle_dynamics_st(list(x), [steering_rate, acceleration], p)

    duration = 3.0
    exact = solve_ivp(rhs, (0.0, duration), x0, rtol=1e-10, atol=1e-10, max_step=0.01).y[:, -1]
    plant.command(command)
    for _ in range(30):
        plant.advance(0.1)
    expected = antenna_of_cog(exact[:2], exact[4], p.b, VEHICLE_2.gps_offset_forward,
                              VEHICLE_2.gps_offset_left)
    assert np.hypot(*(plant.state[:2] - expected)) < 1e-4  # m, after 22 m of driving
    assert plant.state[2] == pytest.approx(exact[4], abs=1e-4)
    assert plant.steering == pytest.approx(exact[2], abs=1e-4)
    assert np.hypot(*(plant.state[:2] - start[:2])) > 15.0


@pytest.mark.parametrize("offset", [(1.25, 0.0), (1.25, 0.4), (-0.5, -0.3)])
def test_ks_antenna_circles_with_radius_sqrt_a2_plus_r_minus_b2(offset):
    a, b = offset
    geometry = VehicleGeometry(vehicle_wheelbase(2), a, b)
    alpha = 0.2
    radius = geometry.wheelbase / math.tan(alpha)  # rear axle (m)
    plant = make_plant("ks", 2, geometry, np.zeros(3), PlantOptions(), initial_steering=alpha,
                       initial_speed=3.0)
    plant.command(np.array([3.0, alpha]))
    points = []
    for _ in range(120):
        plant.advance(0.1)
        points.append(plant.state[:2])
    points = np.array(points)
    # Centre of the rear-axle circle: R to the left of the start heading (east).
    rear_start = np.array([-a, -b])
    centre = rear_start + np.array([0.0, radius])
    distances = np.hypot(*(points - centre).T)
    assert distances == pytest.approx(math.hypot(a, radius - b), abs=1e-6)
    assert abs(math.hypot(a, radius - b) - radius) > 0.01  # the test can tell them apart


@pytest.mark.parametrize("model", ["ks", "st", "mb"])
def test_actuators_stay_within_the_vehicle_limits(model):
    p = vehicle_parameters(1)
    geometry = VehicleGeometry(vehicle_wheelbase(1), 1.25, 0.0)
    plant = make_plant(model, 1, geometry, np.zeros(3), PlantOptions(), initial_speed=2.0)
    dt = 0.01
    steering, speed = [plant.steering], [plant.x[3]]
    for k in range(300):
        target = 1.5 if (k // 60) % 2 == 0 else -1.5  # beyond the 0.91 rad limit
        plant.command(np.array([6.0 if k < 150 else 1.0, target]))
        applied = plant.advance(dt)
        steering.append(applied[1])
        speed.append(plant.x[3])  # the library's own speed, which its input accelerates
    rates = np.abs(np.diff(steering)) / dt
    assert rates.max() <= p.steering.v_max + 1e-9
    assert rates.max() > 0.9 * p.steering.v_max  # it did turn at the limit
    assert np.abs(steering).max() <= p.steering.max + 1e-9
    if model != "mb":  # the multi-body model's speed comes from wheel torques and slip
        assert (np.abs(np.diff(speed)) / dt).max() <= p.longitudinal.a_max * 1.001


def test_kinematic_plant_speed_loop_and_steering_limit():
    options = PlantOptions(speed_time_constant=0.5, acceleration_limit=1.0, steering_limit=0.3,
                           steering_rate_limit=0.5)
    plant = Plant(VehicleGeometry(), np.zeros(3), options)
    plant.command(np.array([5.0, 1.0]))
    speeds, steerings = [], []
    for _ in range(200):
        applied = plant.advance(0.05)
        speeds.append(applied[0])
        steerings.append(applied[1])
    assert np.diff([0.0, *speeds]).max() <= 1.0 * 0.05 + 1e-12
    assert max(steerings) == pytest.approx(0.3)
    assert speeds[-1] == pytest.approx(5.0, abs=0.05)


def test_actuation_delay_holds_the_previous_command():
    geometry = VehicleGeometry(vehicle_wheelbase(2), 1.25, 0.0)
    plant = make_plant("st", 2, geometry, np.zeros(3), PlantOptions(actuation_delay=0.2))
    plant.command(np.array([3.0, 0.0]))
    assert plant.advance(0.2)[0] == pytest.approx(0.0, abs=1e-9)
    assert plant.advance(0.1)[0] > 1.0


def test_sensors_are_seeded_and_biased():
    geometry = VehicleGeometry(vehicle_wheelbase(2), 1.25, 0.0)
    options = PlantOptions(gps_noise_std=0.02, seed=7, speed_bias=0.1, yaw_rate_bias=0.01)
    first = make_plant("st", 2, geometry, np.zeros(3), options, initial_speed=4.0)
    second = make_plant("st", 2, geometry, np.zeros(3), options, initial_speed=4.0)
    other = make_plant("st", 2, geometry, np.zeros(3),
                       PlantOptions(gps_noise_std=0.02, seed=8), initial_speed=4.0)
    assert np.array_equal(first.measure(), second.measure())
    assert not np.array_equal(first.measure(), other.measure())
    assert first.measure_twist() == pytest.approx([4.1, 0.01])


def test_a_controller_geometry_of_another_car_is_refused():
    with pytest.raises(ValueError, match="vehicle_2.yaml"):
        make_plant("st", 2, VehicleGeometry(2.5, 1.25, 0.0), np.zeros(3))


def test_plants_from_schema_values():
    values = resolve({"plant_model": "ks", "vehicle": 3, "wheelbase": vehicle_wheelbase(3),
                      "plant_steering_time_constant": 0.1, "plant_gps_noise_std": 0.01})
    plant = plant_from_values(values, VehicleGeometry.from_parameters(values), np.zeros(3))
    assert isinstance(plant, CommonRoadPlant) and plant.vehicle == 3 and plant.model == "ks"
    assert plant.options == plant_options_from(values)
    assert plant.options.steering_time_constant == 0.1
    assert math.isinf(plant.options.steering_rate_limit)  # 0 in the schema: none of its own
    assert isinstance(plant_from_values(resolve(), VehicleGeometry(), np.zeros(3)), Plant)


def test_multi_body_plant_drives_off_from_rest_under_the_mpc():
    """The library clamps negative wheel spin by editing its argument; the plant must too
    (without, the wheels spin backwards while the speed loop brakes at rest, and it fails)."""
    from mpc_tracker.sim.experiment import run_track

    values = resolve({"plant_model": "mb", "vehicle": 2, "wheelbase": vehicle_wheelbase(2),
                      "steering_limit": 1.066, "steering_rate_limit": 0.4,
                      "acceleration_limit": 11.5})
    run = run_track("s_curve", values, "mpc", 8.0, duration=4.0)
    assert run.metrics["top_speed_m_s"] > 3.0
    assert run.metrics["cross_track_max_m"] < 0.05


def step_steer_yaw_rates(**scales: float) -> np.ndarray:
    """Yaw rate (rad/s) every 50 ms of 0.6 s of ST vehicle 2 at 10 m/s after a 0.05 rad step."""
    values = resolve({"plant_model": "st", "vehicle": 2, "wheelbase": vehicle_wheelbase(2),
                      **{f"plant_{name}": value for name, value in scales.items()}})
    plant = plant_from_values(values, VehicleGeometry.from_parameters(values), np.zeros(3),
                              initial_speed=10.0)
    plant.command(np.array([10.0, 0.05]))
    rates = []
    for _ in range(12):
        plant.advance(0.05)
        rates.append(plant.yaw_rate)
    return np.array(rates)


def test_yaw_inertia_and_cornering_stiffness_scales_change_the_st_step_steer():
    nominal = step_steer_yaw_rates()
    heavier = step_steer_yaw_rates(yaw_inertia_scale=1.3)
    softer = step_steer_yaw_rates(cornering_stiffness_scale=0.7)
    # Each builds the yaw rate up more slowly (0.1 s after the step: 0.092 -> 0.079 and
    # 0.075 rad/s) towards about the same steady turn (vehicle 2 is nearly neutral).
    for scaled in (heavier, softer):
        assert scaled[1] < nominal[1] - 0.01
        assert scaled[-1] == pytest.approx(nominal[-1], rel=0.01)
    assert not np.allclose(heavier, softer, atol=1e-3)
    # Scale 1 is the library's car, exactly.
    assert np.array_equal(step_steer_yaw_rates(yaw_inertia_scale=1.0,
                                               cornering_stiffness_scale=1.0), nominal)
    geometry = VehicleGeometry(vehicle_wheelbase(2), 1.25, 0.0)
    plant = CommonRoadPlant("st", 2, geometry, np.zeros(3), yaw_inertia_scale=1.0,
                            cornering_stiffness_scale=1.0)
    library = vehicle_parameters(2)
    assert plant.parameters.I_z == library.I_z
    assert plant.parameters.tire.p_ky1 == library.tire.p_ky1
    scaled = CommonRoadPlant("st", 2, geometry, np.zeros(3), yaw_inertia_scale=1.3,
                             cornering_stiffness_scale=0.7)
    assert scaled.parameters.I_z == pytest.approx(1.3 * library.I_z)
    assert scaled.parameters.tire.p_ky1 == pytest.approx(0.7 * library.tire.p_ky1)
    with pytest.raises(ValueError, match="must be positive"):
        CommonRoadPlant("st", 2, geometry, np.zeros(3), yaw_inertia_scale=0.0)
