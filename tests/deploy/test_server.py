"""The policy server on a free localhost port: actions equal the in-process policy's, bad requests
get a clear error while it keeps serving, one client at a time, a vanished client is survived."""

import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from manidp.client import PolicyClient, PolicyServerError
from manidp.data import synthetic_joint_trajectory, write_episode
from manidp.data.dataset import EpisodeWindows, load_episode
from manidp.deploy.protocol import pack, unpack
from manidp.deploy.server import PolicyServer, ServerConfig
from manidp.policies.diffusion import DiffusionConfig, DiffusionPolicy
from manidp.policies.safety import SafetyLimits
from manidp.robot import DualArm

TINY = dict(down_dims=(8, 16), step_embed_dim=8, obs_dims={"qpos": 14, "bme_log": 6, "object_state": 0})


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    root = tmp_path_factory.mktemp("eps")
    arm = DualArm.aloha()
    q = synthetic_joint_trajectory(arm.home.numpy(), steps=30, seed=0)
    write_episode(root / "e.hdf5", q, extra={"/observations/bme": arm.bam(torch.from_numpy(q)).numpy()})
    data = EpisodeWindows([load_episode(root / "e.hdf5")])
    torch.manual_seed(0)
    return DiffusionPolicy(DiffusionConfig(**TINY), DiffusionPolicy.fit_normalizers(data))


@pytest.fixture
def server(policy):
    srv = PolicyServer(
        policy, SafetyLimits.for_robot("aloha"), ServerConfig(port=0, robot="aloha", session_timeout_s=0.5)
    )
    assert srv.warm_up(DualArm.aloha().home.numpy()) > 0
    thread = srv.start()
    yield srv
    srv.stop()
    thread.join(5)


def observations(n):
    home = DualArm.aloha().home.numpy()
    return [{"qpos": home + 0.01 * k, "object_state": np.zeros(0)} for k in range(n)]


def test_binds_to_localhost_by_default():
    assert ServerConfig().host == "127.0.0.1"


def test_actions_equal_the_in_process_policy(policy, server):
    from manidp.policies.safety import ActionSafety

    obs = observations(10)
    with PolicyClient("127.0.0.1", server.port) as client:
        client.reset(seed=3)
        remote = [client.act(o) for o in obs]
        assert client.last_reply["step"] == 10 and "applied" in client.last_reply["safety"]
    policy.reset()
    gen, safety, arm = (
        torch.Generator().manual_seed(3),
        ActionSafety(SafetyLimits.for_robot("aloha")),
        DualArm.aloha(),
    )
    for o, r in zip(obs, remote, strict=True):
        local = policy.select_action(
            {**o, "bme": arm.bam(torch.from_numpy(o["qpos"])).numpy()}, generator=gen
        )
        np.testing.assert_allclose(r, safety(local, o["qpos"])[0], atol=1e-6)


def test_bad_requests_get_clear_errors_and_serving_goes_on(server):
    good = observations(1)[0]
    bad = [
        ({"qpos": np.zeros(7), "object_state": np.zeros(0)}, "shape"),
        ({"qpos": np.full(14, np.nan), "object_state": np.zeros(0)}, "NaN"),
        ({"object_state": np.zeros(0)}, "lacks 'qpos'"),
        ({**good, "color": np.zeros(1)}, "unknown keys"),
    ]
    with PolicyClient("127.0.0.1", server.port) as client:
        client.reset()
        for obs, message in bad:
            with pytest.raises(PolicyServerError, match=message):
                client.act(obs)
        assert client.act(good).shape == (14,)
    assert unpack(pack({"a": np.arange(3.0)}))["a"].tolist() == [0.0, 1.0, 2.0]
    reply = server.handle(b"\xc1 not msgpack")
    assert not reply["ok"] and "msgpack" in reply["error"]


def test_one_client_at_a_time(server):
    first = PolicyClient("127.0.0.1", server.port)
    first.reset()
    second = PolicyClient("127.0.0.1", server.port, timeout_s=2)
    with pytest.raises(PolicyServerError, match="busy"):
        second.reset()
    first.close()
    second.reset()  # free once the first said bye
    assert second.act(observations(1)[0]).shape == (14,)
    second.close()


def test_survives_a_client_that_disconnects_mid_request(server):
    code = (
        "import zmq, numpy as np\n"
        "from manidp.deploy.protocol import pack, unpack\n"
        f"s = zmq.Context().socket(zmq.REQ); s.setsockopt(zmq.LINGER, 0); s.connect('tcp://127.0.0.1:{server.port}')\n"
        "s.send(pack({'cmd': 'hello'})); session = unpack(s.recv())['session']\n"
        "obs = {'qpos': np.zeros(14), 'object_state': np.zeros(0)}\n"
        "s.send(pack({'cmd': 'act', 'session': session, 'obs': obs}))\n"  # and leave without the reply
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
    time.sleep(0.6)  # the vanished client's session times out (0.5 s here)
    with PolicyClient("127.0.0.1", server.port) as client:
        client.reset()
        assert client.act(observations(1)[0]).shape == (14,)


def test_a_reading_outside_the_joint_limits_never_moves_the_action_out(server):
    """qpos[0] = 5.0 (limit pi) and qpos[1] = 1e6 are refused in one line, before the policy runs;
    the old server stepped from them and answered 4.83 rad and 1e6 rad."""
    limits = SafetyLimits.for_robot("aloha")
    good = observations(1)[0]
    with PolicyClient("127.0.0.1", server.port) as client:
        for joint, value in ((0, 5.0), (1, 1e6)):
            client.reset(seed=0)
            qpos = good["qpos"].copy()
            qpos[joint] = value
            with pytest.raises(
                PolicyServerError, match=rf"qpos\[{joint}\] = .* lies outside the joint limits"
            ):
                client.act({**good, "qpos": qpos})
            assert "\n" not in client.last_reply["error"]
        client.reset(seed=0)
        qpos = good["qpos"].copy()
        qpos[0] = limits.upper[0] + 0.05  # a little outside: the action stays within the limits
        a = client.act({**good, "qpos": qpos})
        assert np.all(a <= np.asarray(limits.upper)) and np.all(a >= np.asarray(limits.lower))
        assert client.last_reply["safety"]["qpos_outside"] == [0] and client.last_reply["step"] == 1


def test_user_mistakes_get_one_line_errors_not_internal_ones(server, caplog):
    """A ragged qpos list and a boolean seed are the client's mistakes: one line naming the input,
    no traceback in the log (both were 'internal error' before)."""
    import logging

    caplog.set_level(logging.ERROR, logger="manidp.deploy.server")
    hello = server.handle(pack({"cmd": "hello"}))
    session = hello["session"]
    ragged = {"qpos": [[0.0] * 14, [0.0]], "object_state": []}
    reply = server.handle(pack({"cmd": "act", "session": session, "obs": ragged}))
    assert not reply["ok"] and "ragged" in reply["error"] and "internal" not in reply["error"]
    reply = server.handle(pack({"cmd": "reset", "session": session, "seed": True}))
    assert not reply["ok"] and reply["error"] == "seed must be an integer (or null), got True"
    assert server.handle(pack({"cmd": "reset", "session": session, "seed": 7}))["ok"]
    assert not [r for r in caplog.records if "request failed" in r.getMessage()]
    server.handle(pack({"cmd": "bye", "session": session}))


def test_client_refuses_what_it_cannot_send_with_its_own_error(server):
    with PolicyClient("127.0.0.1", server.port) as client:
        client.reset()
        with pytest.raises(PolicyServerError, match="obs cannot be sent"):
            client.act({**observations(1)[0], "note": object()})
        with pytest.raises(PolicyServerError, match="obs cannot be sent"):
            client.act({**observations(1)[0], "note": "text"})
        with pytest.raises(PolicyServerError, match="cannot send 'reset'"):
            client.reset(seed=object())
        assert client.act(observations(1)[0]).shape == (14,)  # the session goes on


def test_ports_outside_the_tcp_range_are_refused(policy):
    from manidp.errors import InvalidInputError

    for port in (70000, -1, 65536):
        with pytest.raises(InvalidInputError, match=rf"port must be in 1\.\.65535.*got {port}"):
            PolicyServer(policy, SafetyLimits.for_robot("aloha"), ServerConfig(port=port))
        with pytest.raises(InvalidInputError, match=r"port must be in 1\.\.65535"):
            PolicyClient("127.0.0.1", port)


def test_an_oversized_request_is_dropped_on_arrival(policy):
    """With a 1 MiB limit, a 5 MiB request never reaches the server's handler (ZeroMQ's MAXMSGSIZE
    drops it as it arrives); PolicyClient refuses it itself from hello's limit; serving goes on."""
    import zmq

    limit = 1024 * 1024
    srv = PolicyServer(
        policy, SafetyLimits.for_robot("aloha"), ServerConfig(port=0, robot="aloha", max_message_bytes=limit)
    )
    thread = srv.start()
    try:
        big = {"qpos": np.zeros(14), "object_state": np.zeros(5 * limit // 8)}
        with PolicyClient("127.0.0.1", srv.port, timeout_s=5) as client:
            client.reset()
            assert client.info["max_message_bytes"] == limit
            with pytest.raises(PolicyServerError, match=rf"beyond the server's limit of {limit} bytes"):
                client.act(big)
            before = srv.requests
            raw = zmq.Context.instance().socket(zmq.REQ)
            raw.setsockopt(zmq.LINGER, 0)
            raw.setsockopt(zmq.RCVTIMEO, 1500)
            raw.connect(f"tcp://127.0.0.1:{srv.port}")
            raw.send(pack({"cmd": "act", "session": client.session, "obs": big}))
            with pytest.raises(zmq.Again):  # dropped, never answered
                raw.recv()
            raw.close()
            assert srv.requests == before
            assert client.act(observations(1)[0]).shape == (14,)
    finally:
        srv.stop()
        thread.join(5)
