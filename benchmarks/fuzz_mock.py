"""Fuzz the mock autopilot's receive path: ``python benchmarks/fuzz_mock.py [--inputs N] [--seed S]``.

Feeds ``MockServer.receive_unguarded`` (the datagram handler without its exception guard) a seeded mix of random
bytes, truncated and oversized frames, bad CRCs, MAVLink 1 and 2 frames, unknown message ids, SET_ATTITUDE_TARGET
with NaN / inf / huge rates and quaternions, COMMAND_LONG / PARAM_SET with NaN and huge params, from several
senders, with a physics step after every few inputs. Prints inputs tried, rejected, crashes (exceptions out of the
handler) and non-finite setpoints (a flown body-rate setpoint, thrust or state that is non-finite, or a thrust
outside [-1, 1]); exits 1 unless both are 0.
"""

from __future__ import annotations

import argparse
import io
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for path in (ROOT, ROOT / "src"):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

from pymavlink.dialects.v10 import ardupilotmega as mavlink1  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from funnelpilot.config import load_config  # noqa: E402
from sitl_mock.server import MockServer, ServerOptions  # noqa: E402
from sitl_mock.settings import settings_from_config  # noqa: E402
from sitl_mock.vehicle import MockVehicle  # noqa: E402

#: Physics steps between two bursts of inputs.
INPUTS_PER_STEP = 4
#: Values that break naive code: non-finite, huge, negative, the float32 extremes.
NASTY = (math.nan, math.inf, -math.inf, 1e38, -1e38, 3.4e38, 1e300, -0.0, 0.0, 1.0, -1.0, 1e-45, 65535.0, 2.0**31)
#: Commands the mock acts on, and a few it does not know.
COMMANDS = (400, 176, 511, 510, 512, 520, 0, 1, 65535, 31000)
PEERS = (("127.0.0.1", 9), ("127.0.0.1", 10))


def _value(rng: np.random.Generator) -> float:
    if rng.random() < 0.5:
        return float(NASTY[rng.integers(len(NASTY))])
    return float(rng.normal(0.0, 10.0 ** rng.integers(-2, 6)))


def _f32(x: float) -> float:
    """x as a float32 field can carry it (pymavlink packs with struct 'f': overflow raises)."""
    if math.isfinite(x) and abs(x) > 3.4e38:
        return math.copysign(math.inf, x)
    return x


class FuzzInputs:
    """Seeded datagrams for the mock's receive path."""

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)
        self.senders = [mavlink2.MAVLink(None, srcSystem=s, srcComponent=c) for s, c in ((255, 190), (66, 1), (1, 1))]
        self.v1 = mavlink1.MAVLink(None, srcSystem=255, srcComponent=190)
        self.kinds: list[Callable[[], bytes]] = [
            self.random_bytes,
            self.setpoint,
            self.setpoint,
            self.command,
            self.command,
            self.param_set,
            self.mutated,
            self.truncated,
            self.oversized,
            self.v1_frame,
            self.unknown_id,
            self.several,
            self.other_message,
            self.engage,
        ]

    def _mav(self) -> mavlink2.MAVLink:
        return self.senders[self.rng.integers(len(self.senders))]

    def random_bytes(self) -> bytes:
        n = int(self.rng.integers(0, 300))
        data = bytearray(self.rng.integers(0, 256, n, dtype=np.uint8).tobytes())
        if n and self.rng.random() < 0.5:
            data[0] = 0xFD if self.rng.random() < 0.7 else 0xFE
        return bytes(data)

    def setpoint(self) -> bytes:
        r = self.rng
        mav = self._mav()
        q = [_f32(_value(r)) for _ in range(4)] if r.random() < 0.5 else [1.0, 0.0, 0.0, 0.0]
        rates = [_f32(_value(r)) for _ in range(3)]
        mask = int(r.choice((128, 0, 7, 64, 135, int(r.integers(0, 256)))))
        thrust = _f32(_value(r)) if r.random() < 0.5 else 0.5
        msg = mav.set_attitude_target_encode(int(r.integers(0, 2**32)), 1, 1, mask, q, *rates, thrust)
        return msg.pack(mav)

    def command(self) -> bytes:
        r = self.rng
        mav = self._mav()
        params = [_f32(_value(r)) if r.random() < 0.6 else float(r.integers(0, 8)) for _ in range(7)]
        command = int(COMMANDS[r.integers(len(COMMANDS))])
        if r.random() < 0.8:
            return mav.command_long_encode(1, 1, command, 0, *params).pack(mav)
        x, y = (int(r.integers(-(2**31), 2**31)) for _ in range(2))
        return mav.command_int_encode(1, 1, 0, command, 0, 0, *params[:4], x, y, params[6]).pack(mav)

    def param_set(self) -> bytes:
        r = self.rng
        mav = self._mav()
        names = (b"MC_ROLLRATE_MAX", b"MC_YAWRATE_MAX", b"COM_OF_LOSS_T", b"MPC_THR_HOVER", b"GUID_OPTIONS", b"XX")
        name = names[r.integers(len(names))]
        if r.random() < 0.3:
            return mav.param_request_read_encode(1, 1, name, int(r.integers(-(2**15), 2**15))).pack(mav)
        return mav.param_set_encode(1, 1, name, _f32(_value(r)), int(r.integers(0, 11))).pack(mav)

    def other_message(self) -> bytes:
        r = self.rng
        mav = self._mav()
        pick = r.integers(4)
        if pick == 0:
            return mav.set_mode_encode(1, int(r.integers(0, 256)), int(r.integers(0, 2**32))).pack(mav)
        if pick == 1:
            rate = int(r.integers(0, 65536))
            return mav.request_data_stream_encode(1, 1, int(r.integers(0, 13)), rate, int(r.integers(0, 2))).pack(mav)
        if pick == 2:
            return mav.timesync_encode(int(r.integers(-(2**62), 2**62)), int(r.integers(-(2**62), 2**62))).pack(mav)
        return mav.param_request_list_encode(1, 1).pack(mav)

    def engage(self) -> bytes:
        """A well-formed engagement from the first sender (arm, a setpoint, the offboard mode), then nasty rates."""
        mav, r = self.senders[0], self.rng
        frames = [mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav)]
        frames.append(mav.set_attitude_target_encode(0, 1, 1, 128, [1, 0, 0, 0], 0.1, 0, 0, 0.5).pack(mav))
        frames.append(mav.command_long_encode(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0).pack(mav))
        frames.append(mav.command_long_encode(1, 1, 176, 0, 1, 4, 0, 0, 0, 0, 0).pack(mav))  # ArduPilot GUIDED
        rates = [_f32(_value(r)) for _ in range(3)]
        frames.append(mav.set_attitude_target_encode(0, 1, 1, 128, [1, 0, 0, 0], *rates, 0.5).pack(mav))
        return b"".join(frames)

    def valid(self) -> bytes:
        return self.kinds[self.rng.integers(1, 6)]()

    def mutated(self) -> bytes:
        data = bytearray(self.valid())
        for _ in range(int(self.rng.integers(1, 4))):
            data[self.rng.integers(len(data))] ^= 1 << int(self.rng.integers(8))
        return bytes(data)

    def truncated(self) -> bytes:
        data = self.valid()
        return data[: int(self.rng.integers(0, len(data)))]

    def oversized(self) -> bytes:
        data = bytearray(self.valid())
        data += self.rng.integers(0, 256, int(self.rng.integers(1, 2000)), dtype=np.uint8).tobytes()
        if self.rng.random() < 0.5:
            data[1] = 255  # a length beyond the datagram
        return bytes(data)

    def v1_frame(self) -> bytes:
        r, mav = self.rng, self.v1
        if r.random() < 0.5:
            rates = [_f32(_value(r)) for _ in range(3)]
            return mav.set_attitude_target_encode(0, 1, 1, 128, [1, 0, 0, 0], *rates, 0.5).pack(mav)
        return mav.command_long_encode(1, 1, 400, 0, _f32(_value(r)), 0, 0, 0, 0, 0, 0).pack(mav)

    def unknown_id(self) -> bytes:
        data = bytearray(self.valid())
        msg_id = int(self.rng.integers(0, 2**24))
        data[7:10] = msg_id.to_bytes(3, "little")
        return bytes(data)

    def several(self) -> bytes:
        return b"".join(
            self.kinds[self.rng.integers(len(self.kinds) - 2)]() for _ in range(int(self.rng.integers(2, 5)))
        )

    def __call__(self) -> bytes:
        return self.kinds[self.rng.integers(len(self.kinds))]()


def new_server(flavor: str = "px4", seed: int = 0) -> MockServer:
    """A mock on a loopback port (replies go to closed ports), armed at boot, in PX4 OFFBOARD-capable state."""
    settings = settings_from_config(load_config(None), flavor, armed_at_boot=True, seed=seed)
    return MockServer(MockVehicle(settings), ServerOptions(bind=("127.0.0.1", 0), target=None), err=io.StringIO())


def setpoint_ok(v: MockVehicle) -> bool:
    """The flown setpoint is finite and thrust in [-1, 1], the state finite. (Body-rate setpoints are flown as sent,
    as PX4 and ArduPilot fly them: finite, but not limited; the rate loop's output is, to [-1, 1].)"""
    rates = v.rate_sp_rad_s
    finite = bool(np.isfinite(rates).all() and math.isfinite(v.thrust) and np.isfinite(v.state.euler_rad).all())
    return finite and bool(np.isfinite(v.state.body_rates_rad_s).all()) and -1.0 <= v.thrust <= 1.0


def run_fuzz(n_inputs: int, seed: int = 0, flavor: str = "px4") -> dict[str, int]:
    """Feed ``n_inputs`` datagrams; the counts (inputs, rejected, crashes, nonfinite, obeyed)."""
    gen = FuzzInputs(seed)
    server = new_server(flavor, seed)
    crashes = nonfinite = 0
    try:
        for i in range(n_inputs):
            data = gen()
            try:
                server.receive_unguarded(data, PEERS[i % len(PEERS)])
            except Exception as exc:  # noqa: BLE001 - counted: the figure this benchmark exists for
                crashes += 1
                if crashes <= 5:
                    print(f"crash on {data.hex()}: {exc!r}", file=sys.stderr)
            if i % INPUTS_PER_STEP == 0:
                server._step()
                if not setpoint_ok(server.vehicle):
                    nonfinite += 1
    finally:
        server.sock.close()
    v = server.vehicle
    rejected = server.rejected + server.bad_signature + v.setpoints_rejected + v.params_rejected
    return {
        "inputs": n_inputs,
        "rejected": rejected,
        "foreign": server.foreign,
        "crashes": crashes,
        "nonfinite": nonfinite,
        "obeyed": v.setpoints_obeyed,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--inputs", type=int, default=100_000)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    totals = {"inputs": 0, "rejected": 0, "foreign": 0, "crashes": 0, "nonfinite": 0, "obeyed": 0}
    start = time.perf_counter()
    for k, flavor in enumerate(("px4", "ardupilot")):
        n = args.inputs // 2 + (args.inputs % 2 if k == 0 else 0)
        for key, value in run_fuzz(n, args.seed + k, flavor).items():
            totals[key] += value
    wall = time.perf_counter() - start
    print(
        f"fuzz_mock: inputs tried={totals['inputs']} rejected={totals['rejected']} foreign={totals['foreign']} "
        f"obeyed={totals['obeyed']} crashes={totals['crashes']} non-finite setpoints={totals['nonfinite']} "
        f"wall={wall:.1f} s"
    )
    return 0 if totals["crashes"] == 0 and totals["nonfinite"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
