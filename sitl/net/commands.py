"""The command protocol: COMMAND_LONG and COMMAND_INT (each answered by a COMMAND_ACK, and
the STATUSTEXT the board says with it), and the SET_MODE message. :data:`CommandProtocol.
commands` is the dispatch table from MAV_CMD id to its handler; a command not there is
MAV_RESULT_UNSUPPORTED, as ArduPilot answers."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.net.host import Handlers, Host
from sitl.net.links import Message, Peer
from sitl.vehicle.board import ARM_FORCE_MAGIC, COMPID, UNSUPPORTED, CommandResult
from sitl.vehicle.messages import autopilot_version, home_position
from sitl.vehicle.streams import STREAMED

__all__ = ["CommandProtocol", "Reply"]

m = mavlink


@dataclass(frozen=True)
class Reply:
    """A command's result, and the messages sent after its COMMAND_ACK."""

    result: CommandResult
    then: tuple[Message, ...] = ()


_ACCEPTED = CommandResult(m.MAV_RESULT_ACCEPTED)
CommandHandler = Callable[[Peer, list[float]], Reply]


class CommandProtocol:
    """COMMAND_LONG / COMMAND_INT / SET_MODE for the server ``host``."""

    def __init__(self, host: Host) -> None:
        self.host = host
        self.commands: dict[int, CommandHandler] = {
            m.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            m.MAV_CMD_DO_SET_MODE: lambda _peer, p: Reply(self.host.vehicle.do_set_mode(p)),
            m.MAV_CMD_GET_HOME_POSITION: self._get_home_position,
            m.MAV_CMD_REQUEST_MESSAGE: lambda _peer, p: self._request_message(round(p[0])),
            m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
                lambda _peer, _p: Reply(_ACCEPTED, (autopilot_version(),)),
            m.MAV_CMD_SET_MESSAGE_INTERVAL: lambda peer, p: Reply(
                peer.scheduler.set_message_interval(round(p[0]), p[1])),
            m.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_message_interval,
            m.MAV_CMD_DO_SET_SERVO: lambda _peer, p: Reply(
                self.host.vehicle.do_set_servo(round(p[0]), round(p[1]))),
            m.MAV_CMD_DO_SET_ACTUATOR: lambda _peer, p: Reply(
                self.host.vehicle.do_set_actuator(p)),
        }

    def handlers(self) -> Handlers:
        return {
            m.MAVLINK_MSG_ID_COMMAND_LONG: self._on_command_long,
            m.MAVLINK_MSG_ID_COMMAND_INT: self._on_command_int,
            m.MAVLINK_MSG_ID_SET_MODE: self._on_set_mode,
        }

    # ---- the messages
    def _on_command_long(self, peer: Peer, msg: Message) -> None:
        if msg.target_component not in (0, COMPID):
            return
        params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                  msg.param7]
        self.command(peer, msg, msg.command, params)

    def _on_command_int(self, peer: Peer, msg: Message) -> None:
        if msg.target_component not in (0, COMPID):
            return
        params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z]
        self.command(peer, msg, msg.command, params)

    def _on_set_mode(self, peer: Peer, msg: Message) -> None:
        if not msg.base_mode & m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return
        result = self.host.vehicle.set_mode_message(msg.custom_mode)
        self.ack(peer, msg, m.MAVLINK_MSG_ID_SET_MODE, result)

    def command(self, peer: Peer, msg: Message, command: int, p: list[float]) -> None:
        """One command: its handler, the ack, what follows it; in lockstep a DO_SET_ACTUATOR
        that sets the rudder advances time (one control cycle sends one, rudder and sail
        together)."""
        actuator_set = command == m.MAV_CMD_DO_SET_ACTUATOR and not math.isnan(p[0])
        if command != m.MAV_CMD_DO_SET_ACTUATOR:  # there NaN means "leave as it is"
            p = [0.0 if math.isnan(x) else x for x in p]  # elsewhere an unset param (MAVSDK)
        handler = self.commands.get(command)
        reply = handler(peer, p) if handler is not None else Reply(UNSUPPORTED)
        self.ack(peer, msg, command, reply.result)
        for out in reply.then:
            self.host.send(peer, out)
        if actuator_set and reply.result.ok and self.host.lockstep:
            self.host.lockstep_advance()

    def ack(self, peer: Peer, msg: Message, command: int, result: CommandResult) -> None:
        """COMMAND_ACK to the sender, then the board's STATUSTEXT to everyone."""
        self.host.send(peer, m.MAVLink_command_ack_message(
            command, result.result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
        self.host.statustext(result.text, result.severity)

    # ---- the commands
    def _arm_disarm(self, _peer: Peer, p: list[float]) -> Reply:
        v = self.host.vehicle
        if p[0] == 1.0:
            return Reply(v.arm(self.host.world.t, force=round(p[1]) == ARM_FORCE_MAGIC))
        if p[0] == 0.0:
            return Reply(v.disarm())
        return Reply(CommandResult(m.MAV_RESULT_DENIED))

    def _get_home_position(self, _peer: Peer, _p: list[float]) -> Reply:
        if not self.host.vehicle.position_ready(self.host.world.t):
            return Reply(CommandResult(m.MAV_RESULT_FAILED))
        return Reply(_ACCEPTED, (home_position(self.host.view()),))

    def _get_message_interval(self, peer: Peer, p: list[float]) -> Reply:
        msg_id = round(p[0])
        interval = m.MAVLink_message_interval_message(msg_id, peer.scheduler.interval_us(msg_id))
        return Reply(_ACCEPTED, (interval,))

    def _request_message(self, msg_id: int) -> Reply:
        if msg_id == m.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return Reply(_ACCEPTED, (autopilot_version(),))
        if msg_id == m.MAVLINK_MSG_ID_HEARTBEAT:
            return Reply(_ACCEPTED, (self.host.vehicle.heartbeat(),))
        if msg_id in STREAMED:
            out = self.host.telemetry(msg_id, self.host.view())
            return Reply(_ACCEPTED, tuple(out)) if out else Reply(
                CommandResult(m.MAV_RESULT_FAILED))
        return Reply(UNSUPPORTED)
