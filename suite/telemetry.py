"""Per-run telemetry in MCAP, plottable in Foxglove and readable by the ``mcap`` tools.

Channels (docs/TELEMETRY.md):

``/wfs/slopes``   aobench.Array   (protobuf) slopes (B, n_slopes) px, every ``every``-th frame
``/dm/command``   aobench.Array   (protobuf) DM command (B, n_act) m, every ``every``-th frame
``/loop/metrics`` aobench.Metrics (JSON) residual rms (nm), H-band Strehl, latency (ms), reward (m²), every frame
``/loop/events``  aobench.Event   (JSON) phase changes and episode ends

Arrays are protobuf messages with ``repeated float data`` (row-major, with their shape), so a
viewer plots any element over time (``/dm/command.data[12]``) and a read gives back exactly
what was written; files of format 1 (JSON with base64 bytes) still read. Each schema is
written once. Log time = the run's wall-clock start + frame / frame rate (ns); the start is
also in the metadata.
"""

import base64
import datetime
import functools
import json
import time
from pathlib import Path

import numpy as np

from .errors import AobenchError

__all__ = ["TelemetryWriter", "read_telemetry", "telemetry_summary", "TOPICS", "FORMAT"]

#: 2: protobuf arrays and a wall-clock start; 1: JSON arrays of base64 float32 bytes
FORMAT = 2

_METRICS = {"title": "aobench.Metrics", "type": "object", "properties": {
    "frame": {"type": "integer"},
    "residual_rms_nm": {"type": "array", "items": {"type": "number"}, "description": "per loop, nm"},
    "strehl_h": {"type": "array", "items": {"type": "number"}, "description": "per loop, Maréchal"},
    "latency_ms": {"type": "number", "description": "controller act() time, ms"},
    "reward": {"type": "array", "items": {"type": "number"}, "description": "per loop, −‖C·w‖², m²"},
    "dropped_lenslets": {"type": "array", "items": {"type": "integer"},
                         "description": "per loop, lenslets below the WFS flux floor"}}}
_EVENT = {"title": "aobench.Event", "type": "object", "properties": {
    "frame": {"type": "integer"},
    "kind": {"type": "string", "description": "phase | episode_end"},
    "name": {"type": "string", "description": "learning | transient | evaluation, or the episode index"},
    "fields": {"type": "object", "description": "episode statistics (Strehl, reward, training loss, ...)"}}}

#: topic → schema name
TOPICS = {"/wfs/slopes": "aobench.Array", "/dm/command": "aobench.Array", "/loop/metrics": "aobench.Metrics",
          "/loop/events": "aobench.Event"}


@functools.cache
def _array_type():
    """The ``aobench.Array`` protobuf class and its FileDescriptorSet bytes (the MCAP schema):
    ``int64 frame = 1; string unit = 2; repeated uint32 shape = 3; repeated float data = 4``."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    f = descriptor_pb2.FieldDescriptorProto
    proto = descriptor_pb2.FileDescriptorProto(name="aobench/array.proto", package="aobench", syntax="proto3")
    msg = proto.message_type.add(name="Array")
    for number, (name, kind, label) in enumerate((("frame", f.TYPE_INT64, f.LABEL_OPTIONAL),
                                                  ("unit", f.TYPE_STRING, f.LABEL_OPTIONAL),
                                                  ("shape", f.TYPE_UINT32, f.LABEL_REPEATED),
                                                  ("data", f.TYPE_FLOAT, f.LABEL_REPEATED)), start=1):
        msg.field.add(name=name, number=number, type=kind, label=label)
    pool = descriptor_pool.DescriptorPool()
    pool.Add(proto)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName("aobench.Array"))
    return cls, descriptor_pb2.FileDescriptorSet(file=[proto]).SerializeToString()


def _array_message(frame: int, a: np.ndarray, unit: str) -> bytes:
    a = np.asarray(a, dtype=np.float32)
    msg = _array_type()[0](frame=frame, unit=unit, shape=list(a.shape))
    msg.data.extend(a.ravel().tolist())
    return msg.SerializeToString()


def _read_array(encoding: str, data: bytes) -> tuple[int, np.ndarray]:
    """(frame, array) of an ``aobench.Array`` message of either format."""
    if encoding == "protobuf":
        msg = _array_type()[0].FromString(data)
        return int(msg.frame), np.asarray(msg.data, dtype=np.float32).reshape(tuple(msg.shape))
    msg = json.loads(data)  # format 1
    return msg["frame"], np.frombuffer(base64.b64decode(msg["data"]), dtype=msg["dtype"]).reshape(msg["shape"])


class TelemetryWriter:
    """Writes one run's MCAP file. ``every`` decimates the array channels (1 = every frame)."""

    def __init__(self, path, frame_rate_hz: float, every: int = 1, metadata: dict | None = None):
        from mcap.writer import Writer
        if every < 1:
            raise AobenchError(f"telemetry every = {every}: must be ≥ 1 (or switch telemetry off)")
        self.path, self.every, self.dt_ns = Path(path), every, 1e9 / frame_rate_hz
        self.start_ns = time.time_ns()
        self._file = open(self.path, "wb")
        self._w = Writer(self._file)
        self._w.start(profile="", library="aobench")
        schemas = {"aobench.Array": self._w.register_schema("aobench.Array", "protobuf", _array_type()[1])}
        for schema in (_METRICS, _EVENT):
            schemas[schema["title"]] = self._w.register_schema(schema["title"], "jsonschema", json.dumps(schema).encode())
        self._channels = {topic: self._w.register_channel(topic, "protobuf" if name == "aobench.Array" else "json",
                                                          schemas[name]) for topic, name in TOPICS.items()}
        self._seq = 0
        start = datetime.datetime.fromtimestamp(self.start_ns / 1e9, datetime.timezone.utc)
        meta = {**(metadata or {}), "telemetry_format": FORMAT, "start_ns": self.start_ns,
                "start_utc": start.isoformat(timespec="milliseconds")}
        self._w.add_metadata("aobench", {k: json.dumps(v) for k, v in meta.items()})

    def _log(self, topic: str, frame: int, msg) -> None:
        t = self.start_ns + int(round(frame * self.dt_ns))
        self._seq += 1
        data = msg if isinstance(msg, bytes) else json.dumps(msg).encode()
        self._w.add_message(self._channels[topic], t, data, t, self._seq)

    def frame(self, frame: int, slopes, command, residual_rms_m, strehl_h, latency_s: float, reward,
              dropped_lenslets=None) -> None:
        """One loop frame: slopes (B, n_slopes) px, command (B, n_act) m, per-loop metrics (B,),
        ``latency_s`` NaN on a frame the controller was not called (real-time mode: null);
        ``dropped_lenslets`` (B,): lenslets below the WFS's flux floor, without a slope this frame."""
        if frame % self.every == 0:
            self._log("/wfs/slopes", frame, _array_message(frame, slopes, "px"))
            self._log("/dm/command", frame, _array_message(frame, command, "m"))
        msg = {"frame": frame, "residual_rms_nm": [float(x) * 1e9 for x in residual_rms_m],
               "strehl_h": [float(x) for x in strehl_h], "latency_ms": float(latency_s) * 1e3 if np.isfinite(latency_s) else None,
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
    if path.is_dir():
        raise AobenchError(f"telemetry file {path} is a folder: give a run's telemetry.mcap")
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
            if channel.topic in arrays:
                frame, raw = _read_array(channel.message_encoding, message.data)
                arrays[channel.topic][0].append(frame)
                arrays[channel.topic][1].append(raw)
            elif channel.topic == "/loop/metrics":
                metrics.append(json.loads(message.data))
            elif channel.topic == "/loop/events":
                events.append(json.loads(message.data))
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
           **{k: t["metadata"].get(k) for k in ("scenario", "profile", "controller", "seed")},
           "telemetry_format": t["metadata"].get("telemetry_format", 1), "start_utc": t["metadata"].get("start_utc")}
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
