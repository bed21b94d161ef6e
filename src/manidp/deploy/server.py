"""A policy server for a robot computer: ZeroMQ (a ROUTER socket; clients use REQ) with msgpack.

It binds to 127.0.0.1 unless told otherwise and serves one client at a time: "hello" opens a
session (a second client is refused with a clear "busy" reply until the first says "bye" or has
been silent for `session_timeout_s`). Each "act" request is validated (keys, shapes, dtypes, NaN)
before the policy sees it; a bad request gets an error reply and the server keeps serving. Every
action passes the safety limits (`manidp.policies.safety`) and the reply says which were applied.
A client that disconnects mid-request loses its reply; nothing else happens. A request larger than
`max_message_bytes` is dropped by ZeroMQ on arrival (its `MAXMSGSIZE`; the sender is disconnected),
before it is buffered; `hello` tells the limit, so `PolicyClient` refuses such a request itself.

    hello                  -> {ok, session, policy, obs_keys, cameras, action_dim, max_message_bytes}
    reset {seed}           -> {ok}                        (new episode; seeds the sampling noise)
    act {obs}              -> {ok, action (14,), safety {...}, step, server_ms}
    bye                    -> {ok}
"""

from __future__ import annotations

import inspect
import logging
import secrets
import threading
import time
import traceback
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from manidp.deploy.protocol import DEFAULT_MAX_MESSAGE_BYTES, pack, unpack
from manidp.errors import InvalidInputError, ManidpError, ShapeError
from manidp.policies.safety import ActionSafety, SafetyLimits

log = logging.getLogger(__name__)


@dataclass
class ServerConfig:
    host: str = "127.0.0.1"
    port: int = 8765
    robot: str | None = None  # computes the BME from qpos when a request has none
    kind: str | None = None  # "bam" / "brm"; default: the policy's
    session_timeout_s: float = 30.0
    seed: int = 0
    max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES  # larger requests are dropped on arrival

    def check(self) -> None:
        """One clear line for a port outside 0..65535 (0: a free one) or a bad size limit."""
        if isinstance(self.port, bool) or not isinstance(self.port, int) or not 0 <= self.port <= 65535:
            raise InvalidInputError(f"port must be in 1..65535 (0: pick a free one), got {self.port!r}")
        if not isinstance(self.max_message_bytes, int) or self.max_message_bytes < 1024:
            raise InvalidInputError(
                f"max_message_bytes must be an integer >= 1024, got {self.max_message_bytes!r}"
            )


class PolicyServer:
    """Serve `policy` (any manidp policy) with `limits` applied to every action."""

    def __init__(self, policy: Any, limits: SafetyLimits, config: ServerConfig | None = None) -> None:
        import zmq

        self.policy, self.config = policy, config or ServerConfig()
        self.config.check()
        self.safety = ActionSafety(limits)
        self.robot = self.config.robot or getattr(policy, "robot", None)
        guidance = getattr(policy, "guidance_config", None)
        self.kind = self.config.kind or getattr(guidance, "kind", None) or "bam"
        self._arm = None
        params = inspect.signature(policy.select_action).parameters
        self._takes_generator = "generator" in params
        self._ctx = zmq.Context()
        self._socket = self._ctx.socket(zmq.ROUTER)
        self._socket.setsockopt(zmq.LINGER, 0)
        self._socket.setsockopt(zmq.MAXMSGSIZE, self.config.max_message_bytes)
        try:
            if self.config.port == 0:
                self.port = self._socket.bind_to_random_port(f"tcp://{self.config.host}")
            else:
                self._socket.bind(f"tcp://{self.config.host}:{self.config.port}")
                self.port = self.config.port
        except zmq.ZMQError as err:
            self._socket.close()
            raise InvalidInputError(
                f"cannot listen on {self.config.host}:{self.config.port} ({err})"
            ) from err
        self._session: str | None = None
        self._last_seen = 0.0
        self._generator = torch.Generator().manual_seed(self.config.seed)
        self._step = 0
        self._stop = threading.Event()
        self.requests = 0

    # ------------------------------------------------------------------ loop
    def serve_forever(self) -> None:
        import zmq

        poller = zmq.Poller()
        poller.register(self._socket, zmq.POLLIN)
        log.info(
            "serving %s on tcp://%s:%d", getattr(self.policy, "name", "policy"), self.config.host, self.port
        )
        try:
            while not self._stop.is_set():
                if not dict(poller.poll(100)):
                    continue
                frames = self._socket.recv_multipart()
                if len(frames) < 2:
                    continue
                identity, payload = frames[0], frames[-1]
                reply = self.handle(payload)
                try:
                    self._socket.send_multipart([identity, b"", pack(reply)], zmq.NOBLOCK)
                except zmq.ZMQError:  # the client is gone: its reply is dropped
                    pass
        finally:
            self._socket.close()
            self._ctx.term()

    def start(self) -> threading.Thread:
        """Serve in a daemon thread (for tests and notebooks); `stop()` ends it."""
        thread = threading.Thread(target=self.serve_forever, daemon=True, name="manidp-serve")
        thread.start()
        return thread

    def stop(self) -> None:
        self._stop.set()

    def warm_up(self, qpos: np.ndarray) -> float:
        """Sample one chunk for a made-up observation at `qpos` (14,), so the first client's request
        does not pay for lazy initialisation (e.g. compiling the guidance kernel); returns seconds."""
        start = time.perf_counter()
        obs = self.check_observation({"qpos": np.asarray(qpos, dtype=np.float64), **self._dummy_extras()})
        self.policy.reset()
        self.policy.select_action(obs)
        self.policy.reset()
        return time.perf_counter() - start

    def _dummy_extras(self) -> dict[str, Any]:
        cfg = getattr(self.policy, "config", None)
        dims = dict(getattr(cfg, "obs_dims", {}) or {})
        extras: dict[str, Any] = {"object_state": np.zeros(int(dims.get("object_state", 0)))}
        if self.robot is None:
            extras["bme"] = np.eye(3) * 0.01
        cams = list(getattr(cfg, "cameras", ()))
        if cams:
            size = tuple(getattr(cfg, "image_size", (96, 96)))
            extras["images"] = {c: np.zeros((*size, 3), np.uint8) for c in cams}
        return extras

    # -------------------------------------------------------------- requests
    def handle(self, payload: bytes) -> dict[str, Any]:
        """One request -> its reply (never raises for a bad request)."""
        self.requests += 1
        try:
            message = unpack(payload, self.config.max_message_bytes)
            cmd = message.get("cmd")
            if cmd == "hello":
                return self._hello()
            self._check_session(message)
            if cmd == "reset":
                return self._reset(message.get("seed"))
            if cmd == "act":
                return self._act(message.get("obs"))
            if cmd == "bye":
                self._session = None
                return {"ok": True}
            raise InvalidInputError(f"unknown cmd {cmd!r}; expected hello, reset, act or bye")
        except ManidpError as err:
            return {"ok": False, "error": str(err).splitlines()[0]}
        except Exception as err:  # a bug: log it whole, answer the client, keep serving
            log.error("request failed:\n%s", traceback.format_exc())
            return {"ok": False, "error": f"internal error: {type(err).__name__}: {err}"}

    def _hello(self) -> dict[str, Any]:
        now = time.monotonic()
        if self._session is not None and now - self._last_seen < self.config.session_timeout_s:
            raise InvalidInputError(
                "busy: the server is serving another client (one at a time; try again after it says "
                f"bye or after {self.config.session_timeout_s:g} s of its silence)"
            )
        self._session, self._last_seen = secrets.token_hex(8), now
        self._reset(None)
        cfg = getattr(self.policy, "config", None)
        return {
            "ok": True,
            "session": self._session,
            "policy": getattr(self.policy, "name", type(self.policy).__name__),
            "obs_keys": ["qpos", "object_state"] + ([] if self.robot else ["bme"]),
            "cameras": list(getattr(cfg, "cameras", ())),
            "action_dim": 14,
            "max_message_bytes": self.config.max_message_bytes,
        }

    def _check_session(self, message: dict[str, Any]) -> None:
        if self._session is None or message.get("session") != self._session:
            raise InvalidInputError("no session: send hello first (or the session expired)")
        self._last_seen = time.monotonic()

    def _reset(self, seed: Any) -> dict[str, Any]:
        if seed is not None and (
            isinstance(seed, bool) or not isinstance(seed, int) or not -(2**63) <= seed < 2**64
        ):
            raise InvalidInputError(f"seed must be an integer (or null), got {seed!r}")
        self.policy.reset()
        self.safety.reset()
        self._generator = torch.Generator().manual_seed(self.config.seed if seed is None else seed)
        self._step = 0
        return {"ok": True}

    def _act(self, obs: Any) -> dict[str, Any]:
        start = time.perf_counter()
        obs = self.check_observation(obs)
        self.safety.check_qpos(obs["qpos"])  # a reading no safe action can follow: refused up front
        kwargs = {"generator": self._generator} if self._takes_generator else {}
        action = self.policy.select_action(obs, **kwargs)
        safe, report = self.safety(action, obs["qpos"])
        self._step += 1
        return {
            "ok": True,
            "action": safe,
            "safety": report.to_dict(),
            "step": self._step,
            "server_ms": 1e3 * (time.perf_counter() - start),
        }

    def check_observation(self, obs: Any) -> dict[str, Any]:
        """The request's observation as the policy takes it; a clear error for anything else."""
        if not isinstance(obs, dict):
            raise InvalidInputError("act needs 'obs', a map of arrays (qpos, object_state, bme, images)")
        cfg = getattr(self.policy, "config", None)
        dims = dict(getattr(cfg, "obs_dims", {}) or {})
        out: dict[str, Any] = {}
        out["qpos"] = _array(obs, "qpos", (14,))
        n_obj = int(dims.get("object_state", 0))
        out["object_state"] = (
            _array(obs, "object_state", (n_obj,)) if n_obj or "object_state" in obs else np.zeros(0)
        )
        if "bme" in obs:
            out["bme"] = _array(obs, "bme", (3, 3))
        elif self.robot is not None:
            out["bme"] = self._bme(out["qpos"])
        else:
            raise InvalidInputError("obs lacks 'bme' (3, 3); send it, or start the server with a robot")
        cameras = list(getattr(cfg, "cameras", ()))
        if cameras:
            images = obs.get("images")
            if not isinstance(images, dict):
                raise InvalidInputError(f"obs lacks 'images' for the cameras {cameras}")
            out["images"] = {}
            for cam in cameras:
                img = images.get(cam)
                if (
                    not isinstance(img, np.ndarray)
                    or img.dtype != np.uint8
                    or img.ndim != 3
                    or img.shape[-1] != 3
                ):
                    raise ShapeError(f"obs images/{cam} must be an (H, W, 3) uint8 array")
                out["images"][cam] = img
        unknown = set(obs) - {"qpos", "qvel", "object_state", "bme", "images"}
        if unknown:
            raise InvalidInputError(f"obs has unknown keys {sorted(unknown)}")
        return out

    def _bme(self, qpos: np.ndarray) -> np.ndarray:
        from manidp.robot.dual_arm import DualArm

        if self._arm is None:
            self._arm = DualArm.named(self.robot)
        q = torch.from_numpy(qpos)
        return (self._arm.bam(q) if self.kind == "bam" else self._arm.brm(q)).numpy()


def _array(obs: dict[str, Any], key: str, shape: tuple[int, ...]) -> np.ndarray:
    if key not in obs:
        raise InvalidInputError(f"obs lacks {key!r} {shape}")
    value = obs[key]
    if isinstance(value, list):
        try:
            value = np.asarray(value)
        except (ValueError, TypeError, OverflowError):  # a ragged or mixed list
            raise ShapeError(
                f"obs {key!r} is a ragged or mixed list; expected a numeric array {shape}"
            ) from None
    if not isinstance(value, np.ndarray) or value.dtype.kind not in "fiu":
        raise InvalidInputError(f"obs {key!r} must be a numeric array {shape}")
    if value.shape != shape:
        raise ShapeError(f"obs {key!r} has shape {value.shape}; expected {shape}")
    value = value.astype(np.float64)
    if not np.isfinite(value).all():
        raise InvalidInputError(f"obs {key!r} holds NaN or inf")
    return value
