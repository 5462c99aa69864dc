"""The sitl's message handling in process, in simulated time: commands, mode changes, message
intervals and requests, parameters and setpoint refusals go through the vehicle's real MAVLink
codec and :class:`sitl.dispatch.Dispatcher`, with a list standing in for the sockets."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from support import write_fleet

from fleet.fleetfile import Fleet, load
from fleet.mavlink import MavLink
from fleet.states import CopterMode
from sitl.counters import VehicleCounters
from sitl.dispatch import REFUSAL_TEXT_PERIOD_S, Dispatcher
from sitl.simulator import FleetSim

M = mavlink2
GCS_ADDR = ("127.0.0.1", 14550)
GCS_SYSID, GCS_COMPID = 255, 190
POS_ONLY = (
    M.POSITION_TARGET_TYPEMASK_VX_IGNORE
    | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Fleet:
    # no socket is opened: the port only has to be valid
    return load(write_fleet(tmp_path_factory.mktemp("fleet") / "fleet.toml", 24000))


class Vehicles:
    """A fresh simulated fleet and its dispatcher; what the vehicles send is kept in ``sent``."""

    def __init__(self, fleet: Fleet) -> None:
        self.sim = FleetSim(fleet, "linear4")
        self.counters = [VehicleCounters() for _ in range(self.sim.n)]
        self.sent: list[tuple[int, object, tuple | None]] = []
        self.muted: list[int] = []
        self.dispatcher = Dispatcher(self.sim, self.counters, self.send, self.muted.append)
        self.gcs = MavLink(GCS_SYSID, GCS_COMPID)
        self.links = [MavLink(int(s), 1) for s in self.sim.system_ids]

    def send(self, v: int, msg, addr: tuple | None = None) -> None:
        self.sent.append((v, msg, addr))

    def deliver(self, msg, v: int = 0) -> list[tuple[int, object, tuple | None]]:
        """``msg`` from the GCS to vehicle ``v`` through both codecs; returns what was sent."""
        before = len(self.sent)
        msgs = self.links[v].feed(self.gcs.pack(msg))
        assert msgs, "the vehicle's codec rejected the message"
        self.dispatcher.receive(v, msgs, GCS_ADDR)
        return self.sent[before:]

    def command(self, command: int, *params: float, v: int = 0, target: int | None = None):
        p = [*params] + [0.0] * (7 - len(params))
        sysid = int(self.sim.system_ids[v]) if target is None else target
        return self.deliver(M.MAVLink_command_long_message(sysid, 1, command, 0, *p), v)

    def run(self, duration_s: float) -> None:
        for _ in range(round(duration_s / self.sim.dt_s)):
            self.sim.step()


def only_ack(replies, command: int) -> int:
    """The result of the one COMMAND_ACK among ``replies``, checked to answer the GCS."""
    acks = [(msg, addr) for _, msg, addr in replies if msg.get_type() == "COMMAND_ACK"]
    assert len(acks) == 1, replies
    ack, addr = acks[0]
    assert ack.command == command
    assert (ack.target_system, ack.target_component, addr) == (GCS_SYSID, GCS_COMPID, GCS_ADDR)
    return ack.result


def texts(replies) -> list[str]:
    return [msg.text for _, msg, _ in replies if msg.get_type() == "STATUSTEXT"]


def test_arm_takeoff_and_climb(fleet: Fleet) -> None:
    f = Vehicles(fleet)
    takeoff = (M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 6.0)
    assert only_ack(f.command(*takeoff), M.MAV_CMD_NAV_TAKEOFF) == M.MAV_RESULT_TEMPORARILY_REJECTED
    mode = f.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, CopterMode.GUIDED)
    assert only_ack(mode, M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_ACCEPTED
    arm = f.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert only_ack(arm, M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_ACCEPTED
    assert f.sim.autopilot.armed[0] and not f.sim.autopilot.armed[1:].any()
    assert only_ack(f.command(*takeoff), M.MAV_CMD_NAV_TAKEOFF) == M.MAV_RESULT_ACCEPTED
    f.run(6.0)
    assert f.sim.dynamics.pos_m[0, 2] == pytest.approx(6.0, abs=0.2)
    assert (f.sim.dynamics.pos_m[1:, 2] == 0.0).all()
    assert f.counters[0].commands == 4 and f.counters[0].refused == 0


def test_bad_commands_are_answered_with_their_reason(fleet: Fleet) -> None:
    f = Vehicles(fleet)
    arm = f.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.5)
    assert only_ack(arm, M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_DENIED
    assert texts(arm) == ["Arm: param1 must be 0 or 1"]
    plain = f.command(M.MAV_CMD_DO_SET_MODE, 0, CopterMode.GUIDED)
    assert only_ack(plain, M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_UNSUPPORTED
    auto = f.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, CopterMode.AUTO)
    assert only_ack(auto, M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_FAILED
    assert only_ack(f.command(31337), 31337) == M.MAV_RESULT_UNSUPPORTED
    assert not f.sim.autopilot.armed.any()
    assert f.sim.autopilot.mode[0] == CopterMode.STABILIZE


def test_set_mode_message_is_acked_as_do_set_mode(fleet: Fleet) -> None:
    f = Vehicles(fleet)
    sysid = int(f.sim.system_ids[2])
    msg = M.MAVLink_set_mode_message(sysid, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, CopterMode.LOITER)
    assert only_ack(f.deliver(msg, v=2), M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_ACCEPTED
    assert f.sim.autopilot.mode[2] == CopterMode.LOITER and f.sim.autopilot.mode[0] == CopterMode.STABILIZE


def test_message_interval_set_get_and_restore(fleet: Fleet) -> None:
    f = Vehicles(fleet)
    att = M.MAVLINK_MSG_ID_ATTITUDE
    ok = f.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 50_000)
    assert only_ack(ok, M.MAV_CMD_SET_MESSAGE_INTERVAL) == M.MAV_RESULT_ACCEPTED
    got = f.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, att)
    assert only_ack(got, M.MAV_CMD_GET_MESSAGE_INTERVAL) == M.MAV_RESULT_ACCEPTED
    # the interval goes to every client, before the ack
    (v, interval, addr), _ = got
    assert (v, interval.get_type(), addr) == (0, "MESSAGE_INTERVAL", None)
    assert (interval.message_id, interval.interval_us) == (att, 50_000)
    assert f.sim.streams.interval_us(1, att) == 250_000  # other vehicles keep the default
    f.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 0)
    assert f.sim.streams.interval_us(0, att) == 250_000
    unknown = f.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000)
    assert only_ack(unknown, M.MAV_CMD_SET_MESSAGE_INTERVAL) == M.MAV_RESULT_UNSUPPORTED


def test_requested_message_follows_its_ack(fleet: Fleet) -> None:
    f = Vehicles(fleet)
    replies = f.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert [m.get_type() for _, m, _ in replies] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    assert only_ack(replies, M.MAV_CMD_REQUEST_MESSAGE) == M.MAV_RESULT_ACCEPTED
    assert replies[1][2] == GCS_ADDR
    assert replies[1][1].uid == fleet.vehicles[0].agent_id
    # a guided target exists only armed in GUIDED: nothing to send yet
    none = f.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED)
    assert [m.get_type() for _, m, _ in none] == ["COMMAND_ACK"]
    assert only_ack(none, M.MAV_CMD_REQUEST_MESSAGE) == M.MAV_RESULT_TEMPORARILY_REJECTED


def test_command_for_another_system_is_ignored(fleet: Fleet) -> None:
    f = Vehicles(fleet)
    assert f.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=200) == []
    assert not f.sim.autopilot.armed.any()
    assert (f.counters[0].foreign, f.counters[0].commands, f.counters[0].messages) == (1, 0, 1)


def test_param_set_answers_everyone_and_starts_a_mute(fleet: Fleet) -> None:
    f = Vehicles(fleet)
    sysid = int(f.sim.system_ids[3])

    def param_set(name: str, value: float):
        return f.deliver(M.MAVLink_param_set_message(sysid, 1, name.encode(), value, 9), v=3)

    refused = param_set("WPNAV_SPEED", 1e9)
    assert [(m.get_type(), addr) for _, m, addr in refused] == [
        ("STATUSTEXT", GCS_ADDR),
        ("PARAM_VALUE", None),
    ]
    assert f.counters[3].refusals == {"parameter refused": 1}
    assert f.muted == []
    taken = param_set("SIM_LINK_MUTE", 2.0)
    assert [m.get_type() for _, m, _ in taken] == ["PARAM_VALUE"]
    assert taken[0][1].param_value == 2.0
    assert f.muted == [3]


def test_setpoint_refusals_are_texted_at_most_once_a_period(fleet: Fleet) -> None:
    f = Vehicles(fleet)
    sysid = int(f.sim.system_ids[0])
    target = M.MAVLink_set_position_target_local_ned_message(
        0, sysid, 1, M.MAV_FRAME_LOCAL_NED, POS_ONLY, 1, 2, -5, 0, 0, 0, 0, 0, 0, 0, 0
    )
    first = f.deliver(target)
    assert texts(first) == ["Setpoint refused: not in GUIDED"]
    assert texts(f.deliver(target)) == []
    f.run(REFUSAL_TEXT_PERIOD_S)
    assert texts(f.deliver(target)) == ["Setpoint refused: not in GUIDED"]
    assert f.counters[0].setpoints == 3 and f.counters[0].refusals == {"not in GUIDED": 3}


def test_a_handler_error_is_counted_not_raised(fleet: Fleet, monkeypatch: pytest.MonkeyPatch) -> None:
    f = Vehicles(fleet)

    def broken(vehicle: int) -> None:
        raise RuntimeError("boom")

    monkeypatch.setattr(f.sim.autopilot, "gcs_heartbeat", broken)
    heartbeat = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
    assert f.deliver(heartbeat) == []
    assert f.counters[0].refusals == {"handler error": 1}
    # the next message is handled as usual
    assert only_ack(f.command(31337), 31337) == M.MAV_RESULT_UNSUPPORTED
