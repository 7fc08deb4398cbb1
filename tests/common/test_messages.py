"""Wire codec: round trips, and every rejection reason raises a SchemaError naming it."""

from __future__ import annotations

import logging

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from scenaug.common.errors import SchemaError
from scenaug.common.wire.codec import Codec, RejectionCounter
from scenaug.common.wire.messages import (
    SCHEMA_VERSION,
    ConfigJoin,
    Control,
    EvalResult,
    JoinVerdict,
    Message,
    MessageError,
    PolicyWeights,
    Reason,
    RunConfig,
    Stats,
    TransitionBatch,
)

OBS, ACT = 34, 2
encode, decode = Codec().encode, Codec().decode  # the default limits


def make_batch(n: int = 8, obs_dim: int = OBS, act_dim: int = ACT, seed: int = 0) -> TransitionBatch:
    rng = np.random.default_rng(seed)
    return TransitionBatch.build(
        actor_id="actor-0",
        incarnation="3f2a9c",
        batch_seq=5,
        first_seq=160,
        episode_id=np.full(n, 7),
        step=np.arange(n),
        rho=rng.uniform(1, 3, n),
        policy_version=np.full(n, 12),
        observation=rng.normal(size=(n, obs_dim)),
        action=rng.uniform(-1, 1, (n, act_dim)),
        reward=rng.normal(size=n),
        next_observation=rng.normal(size=(n, obs_dim)),
        terminal=np.arange(n) == n - 1,
        truncated=np.zeros(n, bool), controller=np.zeros(n, np.int32), config_fingerprint="fp",
        policy_generation="gen-1",
    )


def body_of(msg) -> dict:
    return msgpack.unpackb(encode(msg), raw=False)


def pack(body: dict) -> bytes:
    return msgpack.packb(body, use_bin_type=True)


def assert_same_batch(a: TransitionBatch, b: TransitionBatch) -> None:
    for name in ("actor_id", "incarnation", "batch_seq", "first_seq", "policy_generation"):
        assert getattr(a, name) == getattr(b, name)
    for name in ("episode_id", "step", "rho", "policy_version", "observation", "action",
                 "reward", "next_observation", "terminal", "truncated"):  # fmt: skip
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y), name


# ---- round trips -------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(1, 40),
    obs_dim=st.integers(1, 40),
    act_dim=st.integers(1, 4),
    data=st.data(),
)
def test_transition_batch_round_trip(n: int, obs_dim: int, act_dim: int, data: st.DataObject) -> None:
    floats = st.floats(-1e6, 1e6, width=32)
    obs = data.draw(hnp.arrays(np.float32, (n, obs_dim), elements=floats))
    batch = TransitionBatch.build(
        **{**make_batch(n, obs_dim, act_dim).__dict__, "observation": obs, "schema_version": SCHEMA_VERSION}
    )
    codec = Codec(obs_dim=obs_dim, act_dim=act_dim)
    back = codec.decode(codec.encode(batch), TransitionBatch)
    assert_same_batch(batch, back)
    assert back.count == n
    assert np.array_equal(back.seq, np.arange(160, 160 + n))


def test_decoded_arrays_are_read_only_views() -> None:
    back = decode(encode(make_batch()), TransitionBatch)
    assert not back.observation.flags.writeable


@settings(max_examples=25, deadline=None)
@given(
    shapes=st.dictionaries(
        st.text("abcdefgh./_", min_size=1, max_size=12),
        hnp.array_shapes(min_dims=1, max_dims=3, min_side=0, max_side=9),
        min_size=1,
        max_size=6,
    )
)
def test_policy_weights_round_trip(shapes: dict[str, tuple[int, ...]]) -> None:
    rng = np.random.default_rng(1)
    tensors = {k: rng.normal(size=s).astype(np.float32) for k, s in shapes.items()}
    msg = PolicyWeights(version=3, learner_generation="g", learner_session="s", learner_updates=150, env_steps=160, tensors=tensors)
    back = decode(encode(msg), PolicyWeights)
    assert back.version == 3 and back.learner_updates == 150 and back.tensors.keys() == tensors.keys()
    for k, v in tensors.items():
        assert np.array_equal(back.tensors[k], v) and back.tensors[k].shape == v.shape


def test_control_stats_eval_round_trip() -> None:
    ctl = Control(learner_generation="g", learner_session="s1", policy_version=4, warmup=True, stop=False, final=False,
                  config_fingerprint="fp", credit={"9f2c": 640}, acked={"9f2c": 512}, taken={"9f2c": 576})  # fmt: skip
    assert decode(encode(ctl), Control) == ctl
    stats = Stats(role="learner", sender_id="learner", metrics={"learner/loss/q1": 0.5, "n": 3, "s": "x"})
    assert decode(encode(stats), Stats) == stats
    names = tuple(f"env{i}" for i in range(8))
    ev = EvalResult(
        policy_version=9, learner_generation="g", learner_updates=2000, env_steps=2100, task_names=names, scores=np.linspace(0, 1, 8),
        mean_score=0.5, success_rate=np.ones(8), mean_steps=np.full(8, 120.0), outcomes=("reached",) * 8,
        trajectories={"env0/xy": np.zeros((5, 2), np.float32)},
        validation_names=("val/00", "val/01"), validation_scores=np.array([0.25, -1.0]), validation_mean=-0.375,
    )  # fmt: skip
    back = decode(encode(ev), EvalResult)
    assert back.task_names == names and np.array_equal(back.scores, ev.scores)
    assert back.outcomes == ("reached",) * 8
    assert back.trajectories["env0/xy"].shape == (5, 2)


def test_config_messages_round_trip() -> None:
    values = {"name": "sac_saug", "env.reward": "sparse", "env.w_max": 1.5707963267948966, "env.max_steps": 200,
              "augment.enabled": True, "pretrain.map": ""}  # fmt: skip
    served = RunConfig(fingerprint="fp", values=values)
    back = decode(encode(served), RunConfig)
    assert back == served and type(back.values["env.max_steps"]) is int and type(back.values["env.w_max"]) is float
    join = ConfigJoin(source="", values=values)
    assert decode(encode(join), ConfigJoin) == join
    verdict = JoinVerdict(accepted=False, fingerprint="fp", differences=('env.reward: "dense" (learner) vs "sparse" (a3)',))
    assert decode(encode(verdict), JoinVerdict) == verdict
    assert decode(encode(JoinVerdict(accepted=True, fingerprint="fp")), JoinVerdict).differences == ()


@pytest.mark.parametrize(
    ("values", "reason", "match"),
    [
        ({}, Reason.FIELD, "values: expected a non-empty map"),
        ({"env": {"reward": "dense"}}, Reason.FIELD, "values\\['env'\\]: expected a number, got dict"),
        ({"env.reward": ["dense"]}, Reason.FIELD, "expected a number, got list"),
        ({"env.w_max": float("nan")}, Reason.NONFINITE, "values\\['env.w_max'\\]: nan is not finite"),
        ({"env.reward": "dense\nrm -rf"}, Reason.VALUE, "printable"),
        ({"env.reward": "x" * 2000}, Reason.VALUE, "printable"),
        ({"Env.reward": "dense"}, Reason.VALUE, "not a section.key name"),
        ({"env.reward.deep": "dense"}, Reason.VALUE, "not a section.key name"),
        ({"env.seed": 2**63}, Reason.VALUE, "is above"),
        ({f"env.k{i}": i for i in range(600)}, Reason.VALUE, "600 keys, more than 512"),
    ],
)
def test_rejects_bad_config_values(values: dict, reason: Reason, match: str) -> None:
    body = {"schema_version": SCHEMA_VERSION, "type": "RunConfig", "fingerprint": "fp", "values": values}
    rejects(pack(body), reason, match)


def test_rejects_inconsistent_verdicts() -> None:
    body = {"schema_version": SCHEMA_VERSION, "type": "JoinVerdict", "fingerprint": "fp", "batch_key": "", "retry": False}
    rejects(pack({**body, "accepted": True, "differences": ["env.reward"]}), Reason.VALUE, "an acceptance none")
    rejects(pack({**body, "accepted": False, "differences": ["x"], "batch_key": "ab"}), Reason.VALUE, "only in an acceptance")
    rejects(pack({**body, "accepted": True, "differences": [], "batch_key": "XY"}), Reason.VALUE, "lowercase hex")
    rejects(pack({**body, "accepted": True, "differences": [], "retry": True}), Reason.VALUE, "only a refusal")
    rejects(pack({**body, "accepted": False, "differences": []}), Reason.VALUE, "a refusal names its keys")
    rejects(pack({**body, "accepted": 1, "differences": []}), Reason.FIELD, "accepted: expected a bool")
    rejects(pack({**body, "accepted": False, "differences": ["x"] * 65}), Reason.FIELD, "at most 64")
    rejects(pack({**body, "accepted": False, "differences": ["\x1b[2J"]}), Reason.VALUE, "printable")


# ---- rejections --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "acked, match",
    [([1, 2], "acked: expected a map"), ({"t": -1}, r"acked\['t'\]: -1 is below 0"), ({"t": "9"}, r"acked\['t'\]"),
     ({"": 3}, "acked key")],
)  # fmt: skip
def test_control_acked_positions_are_checked(acked: object, match: str) -> None:
    """The acknowledgements an actor forgets its transitions by: a tag -> position map of ints >= 0."""
    body = body_of(Control(learner_generation="g", learner_session="s", policy_version=-1, warmup=True, stop=False,
                           final=False, config_fingerprint="fp"))  # fmt: skip
    assert body["acked"] == {}
    with pytest.raises(MessageError, match=match):
        decode(pack({**body, "acked": acked}), Control)


def rejects(data: bytes, reason: Reason, match: str, expected: type[Message] | None = None, **limits: int) -> None:
    with pytest.raises(SchemaError, match=match) as info:
        Codec(**limits).decode(data, expected)
    assert isinstance(info.value, MessageError) and info.value.reason is reason


@pytest.mark.parametrize("data", [b"\xc1\xc1\xc1", b"\x01", b"not msgpack at all", b""])
def test_rejects_garbage(data: bytes) -> None:
    reason = Reason.TRUNCATED if data == b"" else Reason.GARBAGE
    rejects(data, reason, "garbage|truncated")


def test_rejects_truncated() -> None:
    data = encode(make_batch())
    rejects(data[: len(data) // 2], Reason.TRUNCATED, "truncated")


def test_rejects_wrong_version_and_type() -> None:
    body = body_of(make_batch())
    rejects(pack({**body, "schema_version": SCHEMA_VERSION + 1}), Reason.VERSION, "schema_version")
    rejects(pack({**body, "type": "Pickle"}), Reason.TYPE, "unknown message type")
    rejects(encode(make_batch()), Reason.TYPE, "expected PolicyWeights", expected=PolicyWeights)


def test_rejects_missing_and_unknown_fields() -> None:
    body = body_of(make_batch())
    del body["reward"]
    rejects(pack(body), Reason.FIELD, "missing fields \\['reward'\\]")
    rejects(pack({**body_of(make_batch()), "extra": 1}), Reason.FIELD, "unknown fields \\['extra'\\]")


def test_rejects_wrong_shape() -> None:
    rejects(encode(make_batch(obs_dim=30)), Reason.SHAPE, "observation: shape \\(8, 30\\)")
    rejects(encode(make_batch(act_dim=3)), Reason.SHAPE, "action")
    body = body_of(make_batch())
    body["reward"][1] = [7]  # shape disagrees with the other arrays
    rejects(pack(body), Reason.SHAPE, "reward")
    body = body_of(make_batch())
    body["reward"][2] = body["reward"][2][:-4]  # bytes disagree with the shape
    rejects(pack(body), Reason.SHAPE, "reward: shape \\(8,\\) of <f4 needs 32 bytes, got 28")


def test_rejects_wrong_dtype() -> None:
    body = body_of(make_batch())
    obs = np.frombuffer(body["observation"][2], "<f4").astype("<f8")
    body["observation"] = ["<f8", [8, OBS], obs.tobytes()]
    rejects(pack(body), Reason.DTYPE, "observation: dtype <f8, expected <f4")
    body["observation"] = ["|O", [8, OBS], b"\0" * 8 * OBS * 8]
    rejects(pack(body), Reason.DTYPE, "observation")
    body["observation"] = [">f4", [8, OBS], b"\0" * 8 * OBS * 4]
    rejects(pack(body), Reason.DTYPE, "observation")


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_rejects_nan_and_inf(bad: float) -> None:
    body = body_of(make_batch())
    obs = np.frombuffer(body["next_observation"][2], "<f4").copy()
    obs[17] = bad
    body["next_observation"][2] = obs.tobytes()
    rejects(pack(body), Reason.NONFINITE, "next_observation: contains NaN or infinity")
    with pytest.raises(SchemaError, match="not finite"):
        Stats(role="actor", sender_id="a", metrics={"x": bad})


def test_rejects_oversized() -> None:
    data = encode(make_batch())
    rejects(data, Reason.OVERSIZED, f"size: {len(data)} bytes exceeds max_bytes=100", max_bytes=100)
    with pytest.raises(SchemaError, match="exceeds"):
        Codec(max_bytes=100).encode(make_batch())


def test_rejects_bad_values() -> None:
    body = body_of(make_batch())
    term = np.frombuffer(body["terminal"][2], np.uint8).copy()
    term[0] = 2
    body["terminal"][2] = term.tobytes()
    rejects(pack(body), Reason.VALUE, "terminal: bool bytes")
    rejects(pack({**body_of(make_batch()), "batch_seq": -1}), Reason.VALUE, "batch_seq")
    rejects(pack({**body_of(make_batch()), "actor_id": 3}), Reason.FIELD, "actor_id: expected a string")
    with pytest.raises(SchemaError, match="both"):
        TransitionBatch.build(**{**make_batch().__dict__, "truncated": np.ones(8, bool)})


def test_sender_side_rejects_wrong_dtype_without_casting() -> None:
    kwargs = make_batch().__dict__ | {"reward": np.zeros(8, np.float64)}
    with pytest.raises(SchemaError, match="reward: dtype <f8"):
        TransitionBatch(**kwargs)


# ---- rejection counter -------------------------------------------------------------------


def test_rejection_counter_logs_once_per_sender_and_reason(caplog: pytest.LogCaptureFixture) -> None:
    counter = RejectionCounter()
    codec = Codec()
    bad = {"transitions/a0": [b"\x01", b"\x01", encode(make_batch(obs_dim=3))], "transitions/a1": [b"\x01"]}
    with caplog.at_level(logging.WARNING, logger="scenaug.common.wire.messages"):
        for sender, payloads in bad.items():
            for payload in payloads:
                with pytest.raises(SchemaError) as info:
                    codec.decode(payload, TransitionBatch)
                counter.record(sender, info.value)
    assert counter.counts[("transitions/a0", "garbage")] == 2
    assert counter.counts[("transitions/a0", "shape")] == 1
    assert counter.counts[("transitions/a1", "garbage")] == 1
    assert counter.total == 4 and counter.by_reason() == {"garbage": 3, "shape": 1}
    assert len(caplog.records) == 3
    assert all("rejected message from transitions/a" in r.getMessage() for r in caplog.records)


def test_doctests() -> None:
    import doctest

    from scenaug.common.wire import messages

    assert doctest.testmod(messages).failed == 0
