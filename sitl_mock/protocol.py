"""Bytes in: frame parsing and dispatch, COMMAND_LONG / COMMAND_INT, the mission upload and
download protocol, the parameter protocol and the FTP refusal of the mock.

One link of :class:`sitl_mock.vehicle.MockAutopilot`'s chain of collaborators:
TelemetryMixin < ProtocolMixin;
the shared attributes are declared on :class:`sitl_mock.state.MockState`."""

from __future__ import annotations

from typing import Any

from companion.mavlink import wire
from companion.mavlink.wire import M, MissionItem
from sitl_mock.telemetry import DEFAULT_RATES_HZ, TelemetryMixin

# PX4 has no stream for these: HEARTBEAT is sent by Mavlink's own loop, MISSION_CURRENT by
# MavlinkMissionManager (mavlink_main.cpp, mavlink_mission.cpp)
PX4_NOT_STREAMS = frozenset({M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_MISSION_CURRENT})


class ProtocolMixin(TelemetryMixin):

    def receive(self, data: bytes, now_s: float) -> None:
        msgs = wire.parse(self.mav, data)
        if msgs is None:
            self.stats.bad_frames += 1
            return
        for msg in msgs:
            self.handle(msg, now_s)

    def handle(self, msg: Any, now_s: float) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            if wire.failed_signing(msg):
                self.stats.refused_unsigned_or_forged += 1
            else:
                self.stats.bad_frames += 1
            return
        target = getattr(msg, "target_system", None)
        if target is not None and target not in (0, self.cfg.sysid):
            self.stats.foreign_frames += 1
            return
        if mtype == "SET_ATTITUDE_TARGET":
            self._on_attitude_target(msg, now_s)
        elif mtype in ("COMMAND_LONG", "COMMAND_INT"):
            self._on_command(msg, now_s)
        elif mtype == "MISSION_REQUEST_LIST":
            self._send(M.MAVLink_mission_count_message(msg.get_srcSystem(),
                                                       msg.get_srcComponent(),
                                                       len(self.items), 0))
        elif mtype in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._on_item_request(msg)
        elif mtype == "MISSION_COUNT":
            self._upload = {"count": msg.count, "items": [], "src": (msg.get_srcSystem(),
                                                                    msg.get_srcComponent())}
            self._request_upload_item()
        elif mtype in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._on_upload_item(msg)
        elif mtype in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            self._on_param(msg, now_s)
        elif mtype == "FILE_TRANSFER_PROTOCOL":
            self._on_ftp(msg)

    def _on_command(self, msg: Any, now_s: float) -> None:
        self.stats.commands += 1
        cmd = msg.command
        result = M.MAV_RESULT_UNSUPPORTED
        if cmd == M.MAV_CMD_DO_SET_MODE:
            result = self.set_mode(self.flavour.custom_mode_from_params(msg.param2, msg.param3),
                                   now_s)
        elif cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = msg.param1 >= 0.5
            result = M.MAV_RESULT_ACCEPTED
        elif cmd == M.MAV_CMD_REQUEST_MESSAGE:
            result = self._request_message(int(msg.param1), now_s)
        elif cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(int(msg.param1), msg.param2, now_s)
        self._send(wire.command_ack(cmd, result, msg.get_srcSystem(), msg.get_srcComponent()))

    def _set_interval(self, mid: int, interval_us: float, now_s: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL. PX4 answers FAILED for HEARTBEAT and for any message
        that is not one of its streams, MISSION_CURRENT among them (the mission manager sends
        it): MavlinkReceiver::set_message_interval returns PX4_ERROR for
        MAVLINK_MSG_ID_HEARTBEAT and when get_stream_name(msgId) is null, and the command is
        acked VEHICLE_CMD_RESULT_FAILED (mavlink_receiver.cpp); seen on PX4 SIH b67c65b.
        ArduPilot takes both."""
        px4 = self.flavour.name == "px4"
        if px4 and mid in PX4_NOT_STREAMS:
            return M.MAV_RESULT_FAILED
        if mid not in DEFAULT_RATES_HZ or mid in self.cfg.unstreamed:
            return M.MAV_RESULT_FAILED if px4 else M.MAV_RESULT_DENIED
        if interval_us < 0:
            self.rates_hz[mid] = 0.0
        elif interval_us == 0:
            self.rates_hz[mid] = DEFAULT_RATES_HZ[mid]
        else:
            self.rates_hz[mid] = 1e6 / interval_us
        self._next_due[mid] = now_s
        return M.MAV_RESULT_ACCEPTED

    def _request_message(self, mid: int, now_s: float) -> int:
        """MAV_CMD_REQUEST_MESSAGE: one message now. Both autopilots answer it for their
        streams (ArduPilot GCS_MAVLINK::handle_command_request_message; PX4 MavlinkReceiver,
        the stream's request_message()); HOME_POSITION only once home is set (PX4's
        HOME_POSITION stream sends nothing without a valid home: the request fails)."""
        if mid not in DEFAULT_RATES_HZ:
            return M.MAV_RESULT_DENIED
        if mid == M.MAVLINK_MSG_ID_HOME_POSITION and not self.has_home:
            return M.MAV_RESULT_FAILED
        self._send(self._telemetry_message(mid, now_s))
        return M.MAV_RESULT_ACCEPTED

    def _on_item_request(self, msg: Any) -> None:
        seq = msg.seq
        if not 0 <= seq < len(self.items):
            self._send(M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                     M.MAV_MISSION_INVALID_SEQUENCE, 0))
            return
        it = self.items[seq]
        if seq == 0 and self.rules.first_seq == 1 and not self.has_home:
            # ArduPilot before its home is set: item 0 holds zeros (AP_Mission home slot)
            it = MissionItem(0, it.frame, it.command, 0, 1, 0, 0, 0, 0, 0.0, 0.0, 0.0)
        if msg.get_type() == "MISSION_REQUEST":
            self._send(M.MAVLink_mission_item_message(
                msg.get_srcSystem(), msg.get_srcComponent(), it.seq, it.frame, it.command,
                it.current, it.autocontinue, it.param1, it.param2, it.param3, it.param4,
                it.lat_deg, it.lon_deg, it.alt_m, 0))
        else:
            self._send(wire.mission_item_int(msg.get_srcSystem(), msg.get_srcComponent(), it))

    def _request_upload_item(self) -> None:
        up = self._upload
        assert up is not None
        seq = len(up["items"])
        if up["items"] and up["items"][-1].command in self.rules.rejects:
            # PX4 parse_mavlink_mission_item: an unknown command ends the upload
            self._send(M.MAVLink_mission_ack_message(*up["src"], M.MAV_MISSION_UNSUPPORTED, 0))
            self._upload = None
            return
        if seq >= up["count"]:
            self.items = up["items"]
            self._rebuild_mission()
            self._send(M.MAVLink_mission_ack_message(*up["src"], M.MAV_MISSION_ACCEPTED, 0))
            self._upload = None
            return
        self._send(M.MAVLink_mission_request_int_message(*up["src"], seq, 0))

    def _on_upload_item(self, msg: Any) -> None:
        up = self._upload
        item = wire.decode(msg)
        if up is None or msg.seq != len(up["items"]) or isinstance(item, wire.Invalid):
            return
        up["items"].append(item)
        self._request_upload_item()

    def _on_param(self, msg: Any, now_s: float) -> None:
        """PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET, each answered with PARAM_VALUE
        (unknown names are ignored, as both autopilots do)."""
        mtype = msg.get_type()
        names = [s.name for s in self.params.specs]
        if mtype == "PARAM_REQUEST_LIST":
            for name in names:
                self._send(self.params.param_value_message(name))
            return
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
        name = name.rstrip("\x00")
        if mtype == "PARAM_REQUEST_READ" and 0 <= msg.param_index < len(names):
            name = names[msg.param_index]
        if name not in names:
            return
        if mtype == "PARAM_SET":
            value = self.params.from_wire(name, msg.param_value, msg.param_type)
            self.params.set(name, value)
            self._apply_params(name)
        self._send(self.params.param_value_message(name))

    def _on_ftp(self, msg: Any) -> None:
        """MAVLink FTP is not modelled: every request is answered NAK UnknownCommand (the
        reply the protocol defines), so a GCS that tries FTP first (MAVProxy's param fetch)
        falls back to the parameter protocol at once instead of timing out."""
        req = bytes(msg.payload)
        if len(req) < 12:
            return
        seq = int.from_bytes(req[0:2], "little")
        payload = bytearray(251)
        payload[0:2] = ((seq + 1) & 0xFFFF).to_bytes(2, "little")
        payload[2] = req[2]  # session
        payload[3] = 129  # NAK
        payload[4] = 1  # size: the error code
        payload[5] = req[3]  # the opcode refused
        payload[12] = 7  # UnknownCommand
        self._send(M.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(),
                                                            msg.get_srcComponent(),
                                                            list(payload)))
