"""Per-run telemetry in MCAP (JSON-schema channels that Foxglove and the ``mcap`` CLI open).

Channels (docs/TELEMETRY.md):

``/wfs/slopes``   aobench.Array   slopes (B, n_slopes) px, every ``every``-th frame
``/dm/command``   aobench.Array   DM command (B, n_act) m, every ``every``-th frame
``/loop/metrics`` aobench.Metrics residual rms (nm), H-band Strehl, latency (ms), reward (m²), every frame
``/loop/events``  aobench.Event   phase changes and episode ends

Arrays are little-endian float32 bytes in base64 with their shape, so a read gives back
exactly what was written. Log time = frame / frame rate (ns).
"""

import base64
import functools
import json
from pathlib import Path

import numpy as np

from .errors import AobenchError

__all__ = ["TelemetryWriter", "read_telemetry", "telemetry_summary", "TOPICS"]

_ARRAY = {"title": "aobench.Array", "type": "object", "properties": {
    "frame": {"type": "integer", "description": "loop frame index"},
    "unit": {"type": "string"},
    "dtype": {"type": "string", "const": "<f4"},
    "shape": {"type": "array", "items": {"type": "integer"}, "description": "(B, n): loops × values"},
    "data": {"type": "string", "contentEncoding": "base64", "description": "row-major little-endian float32"}}}
_METRICS = {"title": "aobench.Metrics", "type": "object", "properties": {
    "frame": {"type": "integer"},
    "residual_rms_nm": {"type": "array", "items": {"type": "number"}, "description": "per loop, nm"},
    "strehl_h": {"type": "array", "items": {"type": "number"}, "description": "per loop, Maréchal"},
    "latency_ms": {"type": "number", "description": "controller act() time, ms"},
    "reward": {"type": "array", "items": {"type": "number"}, "description": "per loop, −‖C·w‖², m²"}}}
_EVENT = {"title": "aobench.Event", "type": "object", "properties": {
    "frame": {"type": "integer"},
    "kind": {"type": "string", "description": "phase | episode_end"},
    "name": {"type": "string", "description": "learning | transient | evaluation, or the episode index"},
    "fields": {"type": "object", "description": "episode statistics (Strehl, reward, training loss, ...)"}}}

TOPICS = {"/wfs/slopes": _ARRAY, "/dm/command": _ARRAY, "/loop/metrics": _METRICS, "/loop/events": _EVENT}


def _array_message(frame: int, a: np.ndarray, unit: str) -> dict:
    a = np.ascontiguousarray(a, dtype="<f4")
    return {"frame": frame, "unit": unit, "dtype": "<f4", "shape": list(a.shape),
            "data": base64.b64encode(a.tobytes()).decode()}


class TelemetryWriter:
    """Writes one run's MCAP file. ``every`` decimates the array channels (1 = every frame)."""

    def __init__(self, path, frame_rate_hz: float, every: int = 1, metadata: dict | None = None):
        from mcap.writer import Writer
        if every < 1:
            raise AobenchError(f"telemetry every = {every}: must be ≥ 1 (or switch telemetry off)")
        self.path, self.every, self.dt_ns = Path(path), every, 1e9 / frame_rate_hz
        self._file = open(self.path, "wb")
        self._w = Writer(self._file)
        self._w.start(profile="", library="aobench")
        self._channels = {}
        for topic, schema in TOPICS.items():
            sid = self._w.register_schema(schema["title"], "jsonschema", json.dumps(schema).encode())
            self._channels[topic] = self._w.register_channel(topic, "json", sid)
        self._seq = 0
        if metadata:
            self._w.add_metadata("aobench", {k: json.dumps(v) for k, v in metadata.items()})

    def _log(self, topic: str, frame: int, msg: dict) -> None:
        t = int(round(frame * self.dt_ns))
        self._seq += 1
        self._w.add_message(self._channels[topic], t, json.dumps(msg).encode(), t, self._seq)

    def frame(self, frame: int, slopes, command, residual_rms_m, strehl_h, latency_s: float, reward,
              dropped_lenslets=None) -> None:
        """One loop frame: slopes (B, n_slopes) px, command (B, n_act) m, per-loop metrics (B,);
        ``dropped_lenslets`` (B,): lenslets below the WFS's flux floor, without a slope this frame."""
        if frame % self.every == 0:
            self._log("/wfs/slopes", frame, _array_message(frame, slopes, "px"))
            self._log("/dm/command", frame, _array_message(frame, command, "m"))
        msg = {"frame": frame, "residual_rms_nm": [float(x) * 1e9 for x in residual_rms_m],
               "strehl_h": [float(x) for x in strehl_h], "latency_ms": float(latency_s) * 1e3,
               "reward": [float(x) for x in reward]}
        if dropped_lenslets is not None:
            msg["dropped_lenslets"] = [int(x) for x in dropped_lenslets]
        self._log("/loop/metrics", frame, msg)

    def event(self, frame: int, kind: str, name: str, **fields) -> None:
        self._log("/loop/events", frame, {"frame": frame, "kind": kind, "name": str(name), "fields": fields})

    def close(self) -> None:
        self._w.finish()
        self._file.close()


def _open(path):
    from mcap.reader import make_reader
    path = Path(path)
    if not path.is_file():
        raise AobenchError(f"telemetry file {path} does not exist")
    f = open(path, "rb")
    try:
        return f, make_reader(f)
    except Exception as e:  # the mcap package raises its own errors on a bad file
        f.close()
        raise AobenchError(f"{path}: not a readable MCAP file ({e})") from None


def _readable(fn):
    """``fn(path)`` with any failure of a damaged file (truncated, bit-flipped, not aobench's)
    as one ``AobenchError`` line naming the file."""
    @functools.wraps(fn)
    def wrapper(path):
        try:
            return fn(path)
        except AobenchError:
            raise
        except Exception as e:  # noqa: BLE001  (the mcap reader, json and numpy raise their own errors)
            raise AobenchError(f"{path}: not a readable aobench telemetry file ({type(e).__name__}: {e})") from None
    return wrapper


@_readable
def read_telemetry(path) -> dict:
    """Every channel back as arrays.

    Returns {"slopes": (N, B, n_slopes) float32, "slopes_frame": (N,), "command": ...,
    "command_frame": ..., "residual_rms_nm": (T, B), "strehl_h": (T, B), "latency_ms": (T,),
    "reward": (T, B), "dropped_lenslets": (T, B) (0 in files written before it), "metrics_frame": (T,),
    "events": [dict], "metadata": dict}.
    """
    f, reader = _open(path)
    arrays = {"/wfs/slopes": ([], []), "/dm/command": ([], [])}
    metrics, events = [], []
    with f:
        for _, channel, message in reader.iter_messages():
            msg = json.loads(message.data)
            if channel.topic in arrays:
                raw = np.frombuffer(base64.b64decode(msg["data"]), dtype=msg["dtype"]).reshape(msg["shape"])
                arrays[channel.topic][0].append(msg["frame"])
                arrays[channel.topic][1].append(raw)
            elif channel.topic == "/loop/metrics":
                metrics.append(msg)
            elif channel.topic == "/loop/events":
                events.append(msg)
        f.seek(0)
        meta = {}
        for record in reader.iter_metadata():
            if record.name == "aobench":
                meta = {k: json.loads(v) for k, v in record.metadata.items()}
    out = {"events": events, "metadata": meta}
    for topic, key in (("/wfs/slopes", "slopes"), ("/dm/command", "command")):
        frames, data = arrays[topic]
        out[key] = np.stack(data) if data else np.zeros((0, 0, 0), np.float32)
        out[key + "_frame"] = np.asarray(frames, dtype=np.int64)
    out["metrics_frame"] = np.asarray([m["frame"] for m in metrics], dtype=np.int64)
    for key in ("residual_rms_nm", "strehl_h", "reward"):
        out[key] = np.asarray([m[key] for m in metrics], dtype=np.float64)
    out["latency_ms"] = np.asarray([m["latency_ms"] for m in metrics], dtype=np.float64)
    out["dropped_lenslets"] = np.asarray([m.get("dropped_lenslets", [0]) for m in metrics], dtype=np.int64)
    return out


@_readable
def telemetry_summary(path) -> dict:
    """Channels with message counts, the frame range, the run's metadata and its headline numbers."""
    t = read_telemetry(path)
    f, reader = _open(path)
    with f:
        summary = reader.get_summary()
    if summary is None or not t["metadata"]:
        raise AobenchError(f"{path}: not an aobench telemetry file (no summary or no aobench metadata)")
    counts = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
    out = {"file": str(path), "size_mb": round(Path(path).stat().st_size / 1e6, 3), "channels": counts,
           **{k: t["metadata"].get(k) for k in ("scenario", "profile", "controller", "seed")}}
    if len(t["metrics_frame"]):
        out["frames"] = [int(t["metrics_frame"][0]), int(t["metrics_frame"][-1])]
        out["array_every"] = int(t["metadata"].get("every", 1))
        phases = {e["name"]: e["frame"] for e in t["events"] if e["kind"] == "phase"}
        start = phases.get("evaluation", 0)
        sel = t["metrics_frame"] >= start
        out["evaluation_from_frame"] = int(start)
        out["mean_residual_rms_nm"] = round(float(np.sqrt(np.mean(t["residual_rms_nm"][sel] ** 2))), 3)
        out["mean_frame_strehl_h"] = round(float(np.mean(t["strehl_h"][sel])), 5)
        out["latency_ms_p50"] = round(float(np.median(t["latency_ms"][sel])), 4)
        out["episodes"] = sum(e["kind"] == "episode_end" for e in t["events"])
    return out
