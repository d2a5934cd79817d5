"""The VLM path against a real local HTTP server that answers like a chat-completions endpoint."""

import pytest
from signals import synthetic
from vlm_endpoint import FakeEndpoint

from manilong_ms.decompose import decompose_rules
from manilong_ms.vlm import VLMConfig, VLMError, decompose_vlm


@pytest.fixture()
def demo():
    cmd, op, qv, _ = synthetic([(20, 5, 30), (15, 4, 25)])
    return cmd, op, qv


@pytest.fixture()
def endpoint(demo):
    rules = decompose_rules(*demo)
    ep = FakeEndpoint([dict(stage=p.stage, start=p.start, end=p.end, reason="r") for p in rules.phases])
    yield ep
    ep.close()


def cfg(endpoint, **kw):
    return VLMConfig(base_url=endpoint.url, model="test-model", timeout=kw.pop("timeout", 5.0), retries=3, **kw)


def test_a_valid_answer_is_parsed_and_validated(demo, endpoint, monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", "sk-test")
    result = decompose_vlm(*demo, cfg(endpoint))
    assert [p.stage for p in result.phases] == ["pre-contact", "grasping", "post-contact"] * 2
    assert result.method == "vlm" and "attempt 1" in result.note
    (req,) = endpoint.requests
    assert req["path"] == "/v1/chat/completions" and req["body"]["model"] == "test-model"
    assert req["auth"] == "Bearer sk-test"
    prompt = req["body"]["messages"][0]["content"]
    assert "pre-contact" in prompt and '"gripper_state"' in prompt and '"joint_velocity"' in prompt


@pytest.mark.parametrize("bad", ["malformed", "wrong_order", "http500", "not_chat"])
def test_an_invalid_answer_is_retried(demo, endpoint, bad):
    endpoint.queue = [bad]
    result = decompose_vlm(*demo, cfg(endpoint))
    assert len(endpoint.requests) == 2 and "attempt 2" in result.note and "attempt 1:" in result.note


def test_repeated_malformed_json_fails_with_a_clear_error(demo, endpoint):
    endpoint.queue = ["malformed"] * 3
    with pytest.raises(VLMError, match="not valid JSON"):
        decompose_vlm(*demo, cfg(endpoint))
    assert len(endpoint.requests) == 3


def test_wrong_order_is_reported(demo, endpoint):
    endpoint.queue = ["wrong_order"] * 3
    with pytest.raises(VLMError, match="order requires 'pre-contact'"):
        decompose_vlm(*demo, cfg(endpoint))


def test_timeouts_are_retried_then_fall_back_to_the_rules_when_asked(demo, endpoint):
    endpoint.queue = ["slow"] * 3
    result = decompose_vlm(*demo, cfg(endpoint, timeout=0.3, fallback=True))
    assert result.method == "rules (VLM fallback)" and "no answer within 0.3 s" in result.note
    assert [p.as_dict() for p in result.phases] == [p.as_dict() for p in decompose_rules(*demo).phases]


def test_an_unreachable_endpoint_is_a_clear_error(demo):
    with pytest.raises(VLMError, match="request failed"):
        decompose_vlm(*demo, VLMConfig(base_url="http://127.0.0.1:9/v1", timeout=1.0, retries=1))
