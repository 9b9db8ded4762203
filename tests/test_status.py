"""The status family: one base, a message per member, batch lookups, and the old spellings.

References are written out here: the historical integer codes and strings of each status (what
data sets and user code already compare against), and element-by-element loops for the batch maps.
"""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import robustgrasp as rg
from robustgrasp import kinematics as kin
from robustgrasp import sim
from robustgrasp._status import IntStatus, StrStatus

FAMILY = [rg.PreloadStatus, rg.SimOutcome, rg.ContactMode, rg.ClosureStatus, rg.DesignStatus]


def test_codes_are_the_historical_ones():
    # the values written in data sets and compared against by user code before the family existed
    assert {s.name: int(s) for s in rg.PreloadStatus} == dict(
        OPTIMAL=0, INFEASIBLE=1, NOT_CONVERGED=2, RANK_DEFICIENT=3, TOO_LARGE=4, UNRESOLVED=5)
    assert (sim.HELD, sim.SLIPPED, sim.BROKE) == (0, 1, 2)
    assert (kin.PENETRATING, kin.ROLLING, kin.BREAKING, kin.SLIDING, kin.SLIDING_LEFT,
            kin.SLIDING_RIGHT) == (-1, 0, 1, 2, 3, 4)
    assert kin.MODE_NAMES[3] == "sliding left" and kin.MODE_NAMES[-1] == "penetrating"
    assert [s.value for s in rg.DesignStatus] == ["certified", "uncertified", "infeasible"]
    assert [s.value for s in rg.ClosureStatus] == ["decided", "undecided"]


@pytest.mark.parametrize("cls", FAMILY)
def test_every_member_has_a_message_and_belongs_to_the_family(cls):
    assert issubclass(cls, rg.Status)
    for m in cls:
        assert isinstance(m, rg.Status)
        assert isinstance(m.message, str) and len(m.message) > 10
        # each message opens with the member's own name, so a log line names the status
        assert m.message.split(":")[0] == m.name.lower().replace("_", " ")
        assert m.label == m.name.lower()


def test_int_and_str_members_compare_like_their_values():
    assert rg.PreloadStatus.TOO_LARGE == 4 and isinstance(rg.PreloadStatus.OPTIMAL, int)
    assert issubclass(rg.PreloadStatus, IntStatus) and issubclass(rg.DesignStatus, StrStatus)
    assert rg.DesignStatus.CERTIFIED == "certified" and "infeasible" == rg.DesignStatus.INFEASIBLE
    assert rg.DesignStatus("uncertified") is rg.DesignStatus.UNCERTIFIED
    assert {"decided": 1}[rg.ClosureStatus.DECIDED] == 1  # hashes like the string
    assert json.dumps({"s": rg.DesignStatus.CERTIFIED}) == '{"s": "certified"}'
    assert f"{rg.DesignStatus.INFEASIBLE}" == "infeasible" == str(rg.DesignStatus.INFEASIBLE)
    assert repr(rg.ClosureStatus.UNDECIDED) == "'undecided'"


@pytest.mark.parametrize("shape", [(), (5,), (2, 3), (2, 0)])
def test_messages_and_labels_map_batches_elementwise(shape):
    rng = np.random.default_rng(0)
    codes = rng.integers(0, 5, size=shape)
    msgs = rg.PreloadStatus.messages(codes)
    labels = rg.PreloadStatus.labels(jnp.asarray(codes))
    if shape == ():
        assert msgs == rg.PreloadStatus(int(codes)).message
        assert labels == rg.PreloadStatus(int(codes)).name.lower()
        return
    assert msgs.shape == shape and labels.shape == shape
    for idx in np.ndindex(*shape):
        assert msgs[idx] == rg.PreloadStatus(int(codes[idx])).message
        assert labels[idx] == rg.PreloadStatus(int(codes[idx])).name.lower()


def test_messages_of_str_statuses_and_negative_codes():
    got = rg.DesignStatus.labels(np.array(["infeasible", "certified"]))
    assert got.tolist() == ["infeasible", "certified"]
    assert rg.ContactMode.labels(np.array([-1, 4])).tolist() == ["penetrating", "sliding_right"]


def test_bad_codes_are_refused_with_the_argument_named():
    with pytest.raises(ValueError, match="codes.*7"):
        rg.PreloadStatus.messages(np.array([0, 7]))
    with pytest.raises(ValueError, match="codes"):
        rg.PreloadStatus.messages([0.5])
    with pytest.raises(ValueError, match="codes"):
        rg.DesignStatus.messages(["certifed"])
    with pytest.raises(ValueError, match="codes"):
        jax.jit(lambda s: rg.PreloadStatus.messages(s))(jnp.zeros(2, jnp.int32))


def test_batched_preload_statuses_read_as_messages():
    # a batch of two grasps: one with friction (resists W), one frictionless pair (cannot)
    W = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
    tri = np.array([[1.0, 0.0], [-0.5, 0.75 ** 0.5], [-0.5, -(0.75 ** 0.5)]]) * 0.05

    def solve(mu):
        return rg.min_preload(rg.Contacts.planar(tri, -tri / 0.05, mu=mu), W).status

    st = np.array([int(solve(0.8)), int(solve(0.0))])
    msgs = rg.PreloadStatus.messages(st)
    assert msgs[0].startswith("optimal") and not msgs[1].startswith("optimal")


def test_classify_returns_contact_modes():
    c = rg.Contacts.planar([[1.0, 0.0], [-1.0, 0.0]], [[-1.0, 0.0], [1.0, 0.0]], mu=0.5)
    modes = kin.classify(jnp.array([0.0, 1.0, 0.0]), c)  # translate along +y
    # contact 0: t = (n_y, -n_x) = (0, 1): moves along +t -> sliding right; contact 1 along -t
    assert rg.ContactMode.labels(modes).tolist() == ["sliding_right", "sliding_left"]
    assert modes[0] == kin.SLIDING_RIGHT == rg.ContactMode.SLIDING_RIGHT


def test_sim_outcomes_are_members():
    assert sim.HELD is rg.SimOutcome.HELD and sim.BROKE is rg.SimOutcome.BROKE
    st = np.array([[0, 1], [2, 0]])
    assert rg.SimOutcome.labels(st).tolist() == [["held", "slipped"], ["broke", "held"]]


def test_closure_status_is_a_family_member_and_a_string():
    c = rg.Contacts.planar([[1.0, 0.0], [-1.0, 0.0]], [[-1.0, 0.0], [1.0, 0.0]], mu=0.5)
    r = rg.force_closure(c)
    assert r.status == "decided" and r.status is rg.ClosureStatus.DECIDED
    assert r.message == rg.ClosureStatus.DECIDED.message


def test_design_status_is_converted_and_validated():
    fields = dict(problem=None, params=None, frame_angles=None, contacts=None, preload=None,
                  value=float("inf"), margin=float("-inf"), message="m", certificate=None,
                  search=rg.CEM(), history={}, evaluations=0, time=0.0)
    d = rg.GraspDesign(status="infeasible", **fields)
    assert d.status is rg.DesignStatus.INFEASIBLE and not d.feasible and not d.certified
    d = rg.GraspDesign(status=rg.DesignStatus.CERTIFIED, **fields)
    assert d.feasible and d.certified and d.status == "certified"
    with pytest.raises(ValueError, match="status"):
        rg.GraspDesign(status="ok", **fields)
