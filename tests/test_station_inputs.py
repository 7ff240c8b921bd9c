"""Navdata to NavSample: the frame D -> B conversion the station, lock-step and replay share."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autoland.ardrone.navdata import (
    DemoOption,
    DroneState,
    bootstrap_navdata_bytes,
    demo_navdata_bytes,
    parse_navdata,
)
from autoland.station.inputs import nav_sample_from_navdata
from conftest import fixture_file


def _navdata(theta=0.0, phi=0.0, psi=0.0, altitude=1.0, vx=0.0, vy=0.0, vz=0.0, major=3, battery=77, state=1):
    demo = DemoOption.from_si(major, 0, battery, theta, phi, psi, altitude, vx, vy, vz)
    return parse_navdata(demo_navdata_bytes(state, 5, demo))


def test_frame_d_becomes_frame_b_with_the_capture_time():
    # Nose up (theta > 0 in D) is pitch < 0 in B; clockwise psi is negative yaw; y right -> left.
    sample = nav_sample_from_navdata(
        _navdata(theta=0.1, phi=0.2, psi=0.3, altitude=1.25, vx=0.5, vy=0.25, vz=-0.125), t_recv_s=10.0,
        navdata_delay_s=0.04,
    )
    assert sample.t_capture_s == pytest.approx(9.96)
    assert sample.roll_rad == pytest.approx(0.2, abs=1e-6)
    assert sample.pitch_rad == pytest.approx(-0.1, abs=1e-6)
    assert sample.yaw_rad == pytest.approx(-0.3, abs=1e-6)
    assert sample.height_m == pytest.approx(1.25)
    assert sample.velocity_body_m_s == pytest.approx((0.5, -0.25, 0.125), abs=1e-6)
    assert sample.ctrl_state_major == 3 and sample.battery_pct == 77
    assert sample.state_flags & DroneState.FLYING


def test_bootstrap_packets_carry_no_sample():
    navdata = parse_navdata(bootstrap_navdata_bytes(int(DroneState.NAVDATA_BOOTSTRAP), 1))
    assert nav_sample_from_navdata(navdata, 1.0, 0.04) is None


def test_a_real_in_flight_demo_packet():
    data = fixture_file("frezik_UAV-Pilot__nav_data_dump_js_inflight_demo_500B.bin").read_bytes()
    navdata = parse_navdata(data)
    sample = nav_sample_from_navdata(navdata, 5.0, 0.04)
    demo = navdata.demo
    assert sample.height_m == pytest.approx(demo.altitude_m)
    assert sample.yaw_rad == pytest.approx(-demo.psi_rad)
    assert sample.velocity_body_m_s[1] == pytest.approx(-demo.vy_m_s)
    assert 0 <= sample.battery_pct <= 100


_finite = st.floats(-1e4, 1e4, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(_finite, _finite, _finite, st.floats(-10, 10), _finite, _finite, _finite, st.integers(0, 9))
def test_any_demo_values_give_a_finite_sample(theta, phi, psi, altitude, vx, vy, vz, major):
    sample = nav_sample_from_navdata(_navdata(theta, phi, psi, altitude, vx, vy, vz, major), 1.0, 0.04)
    values = (sample.roll_rad, sample.pitch_rad, sample.yaw_rad, sample.height_m, *sample.velocity_body_m_s)
    assert all(math.isfinite(v) for v in values)
    assert sample.ctrl_state_major == major
