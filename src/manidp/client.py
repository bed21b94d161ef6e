"""The robot side of `manidp serve`: a small client with numpy and pyzmq only (no torch).

    from manidp.client import PolicyClient
    with PolicyClient("127.0.0.1", 8765) as client:
        client.reset(seed=0)
        while running:
            action = client.act({"qpos": qpos, "object_state": obj})   # (14,) joint targets
            robot.command(action)                                      # 10 Hz

`act` raises `PolicyServerError` with the server's one-line message for a refused request (the
server keeps serving), and for a request that cannot be sent (a value that is not a number or an
array, a request beyond the server's `max_message_bytes`); `last_reply["safety"]` says which safety
limit changed the action.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from manidp.deploy.protocol import pack, unpack
from manidp.errors import InvalidInputError, ManidpError


class PolicyServerError(ManidpError):
    """The server refused a request, or did not answer in time."""


class PolicyClient:
    def __init__(self, host: str = "127.0.0.1", port: int = 8765, timeout_s: float = 10.0) -> None:
        import zmq

        if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
            raise InvalidInputError(f"port must be in 1..65535, got {port!r}")
        self.address, self.timeout_ms = f"tcp://{host}:{port}", int(timeout_s * 1000)
        self._ctx = zmq.Context()
        self._socket = None
        self.session: str | None = None
        self.info: dict[str, Any] = {}
        self.last_reply: dict[str, Any] = {}

    def _connect(self) -> None:
        import zmq

        self._socket = self._ctx.socket(zmq.REQ)
        self._socket.setsockopt(zmq.LINGER, 0)
        self._socket.setsockopt(zmq.RCVTIMEO, self.timeout_ms)
        self._socket.setsockopt(zmq.SNDTIMEO, self.timeout_ms)
        self._socket.connect(self.address)

    def _call(self, message: dict[str, Any]) -> dict[str, Any]:
        import zmq

        try:
            payload = pack(message)
        except (TypeError, ValueError, OverflowError) as err:  # InvalidInputError is a ValueError
            raise PolicyServerError(f"cannot send {message.get('cmd')!r}: {err}") from err
        limit = self.info.get("max_message_bytes")
        if isinstance(limit, int) and len(payload) > limit:
            raise PolicyServerError(
                f"the {message.get('cmd')!r} request is {len(payload)} bytes, beyond the server's limit of "
                f"{limit} bytes (manidp serve --max-message-mb); send smaller images"
            )
        if self._socket is None:
            self._connect()
        try:
            self._socket.send(payload)
            reply = unpack(self._socket.recv())
        except zmq.Again as err:
            self._socket.close()  # a REQ socket that missed its reply cannot be reused
            self._socket = None
            raise PolicyServerError(f"no reply from {self.address} within {self.timeout_ms} ms") from err
        self.last_reply = reply
        if not reply.get("ok"):
            raise PolicyServerError(f"server: {reply.get('error', 'unknown error')}")
        return reply

    def hello(self) -> dict[str, Any]:
        self.info = self._call({"cmd": "hello"})
        self.session = self.info["session"]
        return self.info

    def reset(self, seed: int | None = None) -> None:
        """Start an episode (opens the session on first use)."""
        if self.session is None:
            self.hello()
        self._call({"cmd": "reset", "session": self.session, "seed": seed})

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        """The action (14,) for an observation: qpos (14,), object_state (k,), optionally bme (3, 3)
        and images {camera: (H, W, 3) uint8}."""
        if self.session is None:
            self.hello()
        try:
            arrays = _arrays(obs)
        except (TypeError, ValueError, OverflowError) as err:
            raise PolicyServerError(f"obs cannot be sent ({err}); expected a map of numeric arrays") from err
        message = {"cmd": "act", "session": self.session, "obs": arrays}
        return np.asarray(self._call(message)["action"], dtype=np.float64)

    def close(self) -> None:
        if self._socket is not None and self.session is not None:
            try:
                self._call({"cmd": "bye", "session": self.session})
            except PolicyServerError:
                pass
        if self._socket is not None:
            self._socket.close()
        self._socket, self.session = None, None
        self._ctx.term()

    def __enter__(self) -> PolicyClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _arrays(obs: dict[str, Any]) -> dict[str, Any]:
    if not isinstance(obs, dict):
        raise TypeError(f"obs is a {type(obs).__name__}, not a map")
    out: dict[str, Any] = {}
    for key, value in obs.items():
        if isinstance(value, dict):
            out[key] = _arrays(value)
        else:
            a = np.asarray(value)
            out[key] = a if a.dtype == np.uint8 else a.astype(np.float64)
    return out
