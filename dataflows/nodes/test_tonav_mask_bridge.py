"""Contract tests of the mask bridge against the dora-hub nodes' message formats.

The hub nodes are stood in for by `hub_fakes` (their v0.5.0 message handling, the models
replaced by functions), wired to the bridge exactly as `dataflows/robot.yml` wires them.
Run: `/work/venv/py312/bin/python -m pytest dataflows/nodes -q`.
"""

from __future__ import annotations

import datetime
import json
import os
import shutil
import subprocess
import sys
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pytest
import yaml

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from hub_fakes import FakeQwen, FakeSam2, box_masks, frame_pixels, qwen_reply, realsense_frame  # noqa: E402
from tonav_mask_bridge import JOB_KEY, REASON_KEY, MaskBridge, parse_boxes, run  # noqa: E402

DATAFLOWS = HERE.parent
ROBOT_YML = DATAFLOWS / "robot.yml"
TWO_MACHINES_YML = DATAFLOWS / "robot-two-machines.yml"

W, H = 64, 48  # small frames keep the tests fast; one test uses the real 640x480
T0 = 1_797_956_493_000_000_000  # a Unix-ns stamp like time.time_ns()
DT = 33_333_333


def stamp(i: int) -> int:
    return T0 + i * DT


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def request(stamp_ns: int, request_id: int = 1, query: str = "the drawer", width: int = W, height: int = H):
    """The mission's mask_request (tonav-dora/README.md)."""
    metadata = {
        "timestamp": stamp_ns,
        "image_id": "image",
        "width": width,
        "height": height,
        "tonav_request": request_id,
    }
    return pa.array([query]), metadata


def outputs_by_id(outputs):
    return [o[0] for o in outputs]


def assert_empty_answer(output, stamp_ns, request_id, reason=None):
    output_id, array, metadata = output
    assert output_id == "masks"
    assert array.type == pa.bool_()
    assert len(array) == 0
    assert metadata["timestamp"] == stamp_ns
    assert metadata["tonav_request"] == request_id
    assert metadata["width"] == W and metadata["height"] == H
    if reason is not None:
        assert metadata[REASON_KEY] == reason


# ---------------------------------------------------------------------- the wiring


class Graph:
    """The dataflow of robot.yml with the bridge real and the hub nodes faked.

    As dora 1.1 does, it keeps the order of the messages on one input but not across
    inputs: of the messages one node sends in one go, those for different inputs of a
    receiver arrive in the *reverse* order (the worst case). A node can be `hold`-ed (its
    inputs wait) to let other messages overtake its answer. The bridge's `tick` timer is
    played by moving the clock to a held prompt's due time once nothing else is moving.
    """

    def __init__(
        self, bridge: MaskBridge, qwen: FakeQwen, sam2: FakeSam2, clock: Clock, path: Path = ROBOT_YML
    ) -> None:
        descriptor = yaml.safe_load(path.read_text())
        self.bridge = bridge
        self.clock = clock
        self.outputs = {n["id"]: set(n.get("outputs", [])) for n in descriptor["nodes"]}
        self.routes: dict[tuple[str, str], list[tuple[str, str]]] = {}
        for node in descriptor["nodes"]:
            for input_id, source in (node.get("inputs") or {}).items():
                source = source["source"] if isinstance(source, dict) else source
                if source.startswith("dora/"):
                    continue
                src_node, src_output = source.split("/", 1)
                self.routes.setdefault((src_node, src_output), []).append((node["id"], input_id))
        self.handlers = {
            "bridge": bridge.handle,
            "vlm": qwen.on_input,
            "sam2": sam2.on_input,
            "mission": self._to_mission,
            "camera": lambda *a: [],
        }
        self.queue: deque[tuple[str, str, Any, dict]] = deque()
        self.held: dict[str, deque] = {}
        self.mission_got: list[tuple[pa.Array, dict]] = []
        self.sent: list[tuple[str, str]] = []

    def _to_mission(self, input_id, value, metadata):
        if input_id == "masks":
            self.mission_got.append((value, dict(metadata)))
        return []

    def send(self, node: str, output_id: str, value, metadata) -> None:
        self.send_batch(node, [(output_id, value, metadata)])

    def send_batch(self, node: str, outputs) -> None:
        """One node's outputs of one go: per input in order, the inputs in reverse order."""
        groups: dict[tuple[str, str], list] = {}
        for output_id, value, metadata in outputs:
            assert output_id in self.outputs[node], f"{node} sends {output_id!r}, undeclared in the YAML (dora drops it)"
            self.sent.append((node, output_id))
            for dest, input_id in self.routes.get((node, output_id), []):
                groups.setdefault((dest, input_id), []).append((dest, input_id, value, dict(metadata)))
        for group in reversed(list(groups.values())):
            self.queue.extend(group)

    def hold(self, node: str) -> None:
        self.held.setdefault(node, deque())

    def release(self, node: str) -> None:
        self.queue.extend(self.held.pop(node))
        self.pump()

    def pump(self) -> None:
        while True:
            while self.queue:
                dest, input_id, value, metadata = self.queue.popleft()
                if dest in self.held:
                    self.held[dest].append((dest, input_id, value, metadata))
                    continue
                self.send_batch(dest, self.handlers[dest](input_id, value, metadata))
            job = self.bridge.in_flight
            if job is None or job.prompt_due is None or "bridge" in self.held:
                return
            self.clock.t = max(self.clock.t, job.prompt_due)
            self.send_batch("bridge", self.bridge.handle("tick", pa.array([0], type=pa.uint64()), {}))

    def camera(self, i: int, width: int = W, height: int = H, encoding: str = "rgb8") -> int:
        value, metadata = realsense_frame(stamp(i), width, height, encoding)
        self.send("camera", "image", value, metadata)
        self.pump()
        return stamp(i)

    def mission_request(self, stamp_ns: int, request_id: int, query: str = "the drawer", **kw) -> None:
        value, metadata = request(stamp_ns, request_id, query, **kw)
        self.send("mission", "mask_request", value, metadata)
        self.pump()


BOX = [10, 8, 30, 20]


@pytest.fixture
def clock():
    return Clock()


@pytest.fixture
def qwen():
    return FakeQwen(lambda image, texts: qwen_reply([BOX]))


@pytest.fixture
def sam2():
    return FakeSam2()


@pytest.fixture
def bridge(clock):
    return MaskBridge(clock=clock)


@pytest.fixture
def graph(bridge, qwen, sam2, clock):
    return Graph(bridge, qwen, sam2, clock)


def tick(bridge, clock, dt=0.05):
    clock.t += dt
    return bridge.handle("tick", pa.array([0], type=pa.uint64()), {})


def dispatch(bridge, clock, stamp_ns, request_id=5, query="the drawer"):
    """A request for a cached frame, up to its prompt: (vlm_image, sam2_image, vlm_text)."""
    out = bridge.handle("mask_request", *request(stamp_ns, request_id, query))
    assert outputs_by_id(out) == ["vlm_image", "sam2_image"]
    prompt = tick(bridge, clock)
    assert outputs_by_id(prompt) == ["vlm_text"]
    return out[0], out[1], prompt[0]


def vlm_answer(text_output, reply):
    """dora-qwen2-5-vl's answer to our prompt: its metadata copied plus image_id, primitive."""
    return pa.array([reply]), dict(text_output[2], image_id="image", primitive="text")


# ---------------------------------------------------------------------- the chain


def test_stamp_kept_through_the_chain_while_newer_frames_arrive(graph, bridge, qwen, sam2):
    for i in range(5):
        graph.camera(i)
    graph.hold("vlm")
    graph.mission_request(stamp(2), request_id=7)
    # The camera goes on while the VLM thinks; both hub nodes must still see frame 2.
    for i in range(5, 9):
        graph.camera(i)
    graph.hold("sam2")
    graph.release("vlm")
    for i in range(9, 12):
        graph.camera(i)
    graph.release("sam2")

    assert len(graph.mission_got) == 1
    masks, metadata = graph.mission_got[0]
    assert metadata["timestamp"] == stamp(2)
    assert metadata["tonav_request"] == 7
    assert metadata["width"] == W and metadata["height"] == H
    assert JOB_KEY not in metadata and "encoding" not in metadata
    assert masks.type == pa.bool_()
    assert len(masks) == W * H
    np.testing.assert_array_equal(
        masks.to_numpy(zero_copy_only=False).reshape(H, W), box_masks(np.array([BOX]), W, H)[0]
    )
    # Both models ran on exactly the requested frame.
    np.testing.assert_array_equal(qwen.seen[0], frame_pixels(stamp(2), W, H))
    np.testing.assert_array_equal(sam2.segmented[0][0], frame_pixels(stamp(2), W, H))
    np.testing.assert_array_equal(sam2.segmented[0][1], np.array([BOX]))
    # The prompt: one string, image_id naming the VLM's image input.
    texts, text_metadata = qwen.prompts[0]
    assert texts == ["Output the bounding box of the drawer."]
    assert text_metadata["image_id"] == "image"
    assert bridge.counts["answered_masks"] == 1


def test_messages_to_the_hub_nodes_have_their_formats(bridge, clock):
    for i in range(3):
        value, metadata = realsense_frame(stamp(i), W, H)
        assert bridge.handle("image", value, metadata) == []
    (_, image, image_md), (_, image2, image2_md), text_out = dispatch(bridge, clock, stamp(1), 3)
    _, text, text_md = text_out
    _, camera_md = realsense_frame(stamp(1), W, H)
    assert image_md == camera_md  # the camera's metadata unchanged
    assert image2_md == camera_md
    assert image.type == pa.uint8() and len(image) == W * H * 3
    np.testing.assert_array_equal(image.to_numpy().reshape(H, W, 3), frame_pixels(stamp(1), W, H))
    np.testing.assert_array_equal(image2.to_numpy(), image.to_numpy())
    assert text.type == pa.string() and text.to_pylist() == ["Output the bounding box of the drawer."]
    assert text_md["image_id"] == "image"

    out = bridge.handle("text", *vlm_answer(text_out, qwen_reply([BOX, [1, 2, 5, 6]])))
    assert outputs_by_id(out) == ["boxes2d"]
    (_, boxes, boxes_md) = out[0]
    assert boxes.type == pa.int64()
    assert boxes.to_pylist() == BOX + [1, 2, 5, 6]
    assert boxes_md["encoding"] == "xyxy"
    assert boxes_md["image_id"] == "image"
    assert boxes_md["timestamp"] == stamp(1)
    assert boxes_md["tonav_request"] == 3
    assert boxes_md["width"] == W and boxes_md["height"] == H


def test_real_size_bgr8_frames(clock, qwen, sam2):
    bridge = MaskBridge(clock=clock)
    graph = Graph(bridge, qwen, sam2, clock)
    for i in range(3):
        graph.camera(i, 640, 480, "bgr8")
    graph.mission_request(stamp(1), 1, width=640, height=480)
    masks, metadata = graph.mission_got[0]
    assert (metadata["width"], metadata["height"], metadata["timestamp"]) == (640, 480, stamp(1))
    assert len(masks) == 640 * 480
    # bgr8 went through unchanged: the fake hub nodes decoded it back to the RGB pixels.
    np.testing.assert_array_equal(sam2.segmented[0][0], frame_pixels(stamp(1), 640, 480))


def test_two_boxes_two_masks_in_order(graph, qwen):
    boxes = [[0, 0, 10, 10], [20, 20, 40, 30]]
    qwen.answer = lambda image, texts: qwen_reply(boxes)
    graph.camera(0)
    graph.mission_request(stamp(0), 1)
    masks, metadata = graph.mission_got[0]
    assert len(masks) == 2 * W * H
    np.testing.assert_array_equal(
        masks.to_numpy(zero_copy_only=False).reshape(2, H, W), box_masks(np.array(boxes), W, H)
    )


# ---------------------------------------------------------------------- no frame


def test_unknown_stamp_answers_empty_at_once(graph, bridge):
    for i in range(5):
        graph.camera(i)
    graph.mission_request(stamp(2) + 1, request_id=4)
    assert len(graph.mission_got) == 1
    masks, metadata = graph.mission_got[0]
    assert_empty_answer(("masks", masks, metadata), stamp(2) + 1, 4, "frame_unknown")
    assert metadata["image_id"] == "image"
    assert ("bridge", "vlm_image") not in graph.sent
    assert bridge.counts["frame_unknown"] == 1


def test_evicted_stamp_answers_empty(clock):
    bridge = MaskBridge(cache_frames=3, clock=clock)
    for i in range(5):
        bridge.handle("image", *realsense_frame(stamp(i), W, H))
    assert sorted(bridge.frames) == [stamp(2), stamp(3), stamp(4)]
    out = bridge.handle("mask_request", *request(stamp(0), 9))
    assert len(out) == 1
    assert_empty_answer(out[0], stamp(0), 9, "frame_evicted")
    out = bridge.handle("mask_request", *request(stamp(2), 10))
    assert outputs_by_id(out) == ["vlm_image", "sam2_image"]


def test_request_before_its_frame_waits_for_it(bridge, clock):
    bridge.handle("image", *realsense_frame(stamp(0), W, H))
    assert bridge.handle("mask_request", *request(stamp(1), 2)) == []
    clock.t += 0.1
    out = bridge.handle("image", *realsense_frame(stamp(1), W, H))
    assert outputs_by_id(out) == ["vlm_image", "sam2_image"]
    np.testing.assert_array_equal(out[0][1].to_numpy().reshape(H, W, 3), frame_pixels(stamp(1), W, H))


def test_request_before_its_frame_gives_up_when_the_camera_skips_it(bridge):
    bridge.handle("image", *realsense_frame(stamp(0), W, H))
    assert bridge.handle("mask_request", *request(stamp(1), 2)) == []
    out = bridge.handle("image", *realsense_frame(stamp(2), W, H))
    assert len(out) == 1
    assert_empty_answer(out[0], stamp(1), 2, "frame_never_arrived")


def test_request_before_its_frame_gives_up_after_the_wait(bridge, clock):
    assert bridge.handle("mask_request", *request(stamp(1), 2)) == []
    clock.t += 0.6
    out = bridge.handle("unknown", pa.array([0]), {})
    assert len(out) == 1
    assert_empty_answer(out[0], stamp(1), 2, "frame_never_arrived")


def test_no_early_wait_answers_empty_at_once(clock):
    bridge = MaskBridge(early_wait_s=0.0, clock=clock)
    bridge.handle("image", *realsense_frame(stamp(0), W, H))
    out = bridge.handle("mask_request", *request(stamp(1), 2))
    assert len(out) == 1
    assert_empty_answer(out[0], stamp(1), 2, "frame_not_yet_received")


# ---------------------------------------------------------------------- malformed VLM answers


@pytest.mark.parametrize(
    ("reply", "reason"),
    [
        ("I cannot find a drawer in this image.", "vlm_answer_not_json"),
        ("", "vlm_answer_empty"),
        ("```json\n```", "vlm_answer_empty"),
        ("```json\n[]\n```", "vlm_no_boxes"),
        ('```json\n[{"bbox": [1, 2, 3, 4], "label": "drawer"}]\n```', "vlm_no_boxes"),
        ('```json\n[{"bbox_2d": [1, 2, 3], "label": "drawer"}]\n```', "vlm_no_boxes"),
        ('```json\n[{"bbox_2d": ["1", 2, 3, 4]}]\n```', "vlm_no_boxes"),
        ('```json\n[{"bbox_2d": [1, 2, 3, 4],\n```', "vlm_answer_not_json"),
        ('```json\n"a drawer"\n```', "vlm_answer_not_a_list"),
        # Inside the image's bounds nothing is left of these boxes.
        ('```json\n[{"bbox_2d": [100, 100, 200, 200]}, {"bbox_2d": [5, 5, 5, 9]}]\n```', "vlm_no_boxes"),
    ],
)
def test_malformed_vlm_text_answers_empty(graph, bridge, qwen, reply, reason):
    qwen.answer = lambda image, texts: reply
    graph.camera(0)
    graph.mission_request(stamp(0), 5)
    assert len(graph.mission_got) == 1
    masks, metadata = graph.mission_got[0]
    assert_empty_answer(("masks", masks, metadata), stamp(0), 5, reason)
    assert ("bridge", "boxes2d") not in graph.sent
    assert bridge.in_flight is None
    # The bridge is free for the next request.
    qwen.answer = lambda image, texts: qwen_reply([BOX])
    graph.mission_request(stamp(0), 6)
    assert len(graph.mission_got) == 2
    assert len(graph.mission_got[1][0]) == W * H


def test_vlm_answer_that_is_not_a_string(bridge, clock):
    bridge.handle("image", *realsense_frame(stamp(0), W, H))
    *_, text_out = dispatch(bridge, clock, stamp(0), 5)
    out = bridge.handle("text", pa.array([1, 2, 3]), vlm_answer(text_out, "")[1])
    assert len(out) == 1
    assert_empty_answer(out[0], stamp(0), 5, "vlm_answer_not_text")


@pytest.mark.parametrize(
    "reply",
    [
        '```json\n[\n\t{"bbox_2d": [10, 8, 30, 20], "label": "drawer"}\n]\n```',
        '```json [{"bbox_2d": [10, 8, 30, 20], "label": "drawer"}] ```',
        '[{"bbox_2d": [10, 8, 30, 20], "label": "drawer"}]',
        '{"bbox_2d": [10, 8, 30, 20], "label": "drawer"}',
        'Here it is: [{"bbox_2d": [10, 8, 30, 20], "label": "drawer"}].',
        '```json\n[{"bbox_2d": [30, 20, 10, 8], "label": "drawer"}]\n```',  # corners swapped
        '```json\n[{"bbox_2d": [10.4, 7.6, 29.5, 20.2], "label": "drawer"}]\n```',
    ],
)
def test_vlm_answer_forms_give_the_box(bridge, clock, reply):
    bridge.handle("image", *realsense_frame(stamp(0), W, H))
    *_, text_out = dispatch(bridge, clock, stamp(0), 5)
    out = bridge.handle("text", *vlm_answer(text_out, reply))
    assert outputs_by_id(out) == ["boxes2d"]
    assert out[0][1].to_pylist() == BOX


def test_parse_boxes_keeps_labels_and_skips_bad_items():
    boxes, labels, reason = parse_boxes(
        '```json\n[{"bbox_2d": [1, 2, 3, 4], "label": "drawer"}, {"label": "x"}, 7,'
        ' {"bbox_2d": [5, 6, 7, 8], "label": "handle"}]\n```'
    )
    assert reason is None
    assert boxes.tolist() == [[1, 2, 3, 4], [5, 6, 7, 8]]
    assert labels == ["drawer", "handle"]


def test_boxes_are_clipped_to_the_image(bridge, clock):
    bridge.handle("image", *realsense_frame(stamp(0), W, H))
    *_, text_out = dispatch(bridge, clock, stamp(0), 5)
    out = bridge.handle("text", *vlm_answer(text_out, qwen_reply([[-5, -3, 70, 60]])))
    assert out[0][1].to_pylist() == [0, 0, W, H]


def test_resize_ratio_scales_the_boxes_as_the_hub_example(clock):
    bridge = MaskBridge.from_env({"IMAGE_RESIZE_RATIO": "0.5"}, clock=clock)
    assert bridge.box_scale == 2
    bridge.handle("image", *realsense_frame(stamp(0), W, H))
    *_, text_out = dispatch(bridge, clock, stamp(0), 5)
    out = bridge.handle("text", *vlm_answer(text_out, qwen_reply([[5, 4, 15, 10]])))
    assert out[0][1].to_pylist() == BOX
    assert MaskBridge.from_env({}, clock=clock).box_scale == 1
    assert MaskBridge.from_env({"IMAGE_RESIZE_RATIO": "1.0"}, clock=clock).box_scale == 1
    with pytest.raises(ValueError):
        MaskBridge.from_env({"IMAGE_RESIZE_RATIO": "2"})
    with pytest.raises(ValueError):
        MaskBridge.from_env({"IMAGE_RESIZE_RATIO": "0"})


def test_prompt_drops_the_query_article(clock):
    bridge = MaskBridge(clock=clock)
    for query, prompt in [
        ("the drawer", "Output the bounding box of the drawer."),
        ("The toilet lid.", "Output the bounding box of the toilet lid."),
        ("drawer handle", "Output the bounding box of the drawer handle."),
        ("a lamp", "Output the bounding box of the lamp."),
        ("theatre poster", "Output the bounding box of the theatre poster."),
    ]:
        bridge.handle("image", *realsense_frame(stamp(0), W, H))
        *_, text_out = dispatch(bridge, clock, stamp(0), 1, query)
        assert text_out[1].to_pylist() == [prompt]
        bridge.in_flight = None


def test_empty_query_answers_empty(bridge):
    bridge.handle("image", *realsense_frame(stamp(0), W, H))
    out = bridge.handle("mask_request", *request(stamp(0), 1, "  "))
    assert_empty_answer(out[0], stamp(0), 1, "empty_query")


def test_request_size_mismatch_answers_empty(bridge):
    bridge.handle("image", *realsense_frame(stamp(0), W, H))
    out = bridge.handle("mask_request", *request(stamp(0), 1, width=W * 2))
    assert len(out) == 1
    assert out[0][2][REASON_KEY] == "request_size_mismatch"
    assert out[0][2]["width"] == W  # the frame's


# ---------------------------------------------------------------------- frame before prompt


def test_prompt_is_held_until_the_order_delay(bridge, clock):
    bridge.handle("image", *realsense_frame(stamp(0), W, H))
    out = bridge.handle("mask_request", *request(stamp(0), 5))
    assert outputs_by_id(out) == ["vlm_image", "sam2_image"]
    assert tick(bridge, clock, 0.02) == []
    # An answer before the prompt went out cannot be ours.
    assert bridge.handle("text", pa.array([qwen_reply([BOX])]), {"image_id": "image"}) == []
    assert bridge.counts["vlm_out_of_order"] == 1
    out = tick(bridge, clock, 0.03)
    assert outputs_by_id(out) == ["vlm_text"]
    assert tick(bridge, clock) == []  # sent once
    # Any input lets the bridge see the time, not only the tick.
    bridge.in_flight = None
    bridge.handle("mask_request", *request(stamp(0), 6))
    clock.t += 0.05
    out = bridge.handle("image", *realsense_frame(stamp(1), W, H))
    assert outputs_by_id(out) == ["vlm_text"]


def test_no_order_delay_sends_the_prompt_at_once(clock):
    bridge = MaskBridge(order_delay_s=0.0, clock=clock)
    bridge.handle("image", *realsense_frame(stamp(0), W, H))
    out = bridge.handle("mask_request", *request(stamp(0), 5))
    assert outputs_by_id(out) == ["vlm_image", "sam2_image", "vlm_text"]
    with pytest.raises(ValueError):
        MaskBridge(order_delay_s=40.0, timeout_s=30.0)


def test_no_frame_is_sent_to_sam2_between_request_and_boxes(graph, bridge, sam2):
    graph.camera(0)
    graph.hold("vlm")
    graph.mission_request(stamp(0), 1)
    for i in range(1, 10):
        graph.camera(i)
    assert graph.sent.count(("bridge", "sam2_image")) == 1
    np.testing.assert_array_equal(sam2.frames["image"], frame_pixels(stamp(0), W, H))


# ---------------------------------------------------------------------- one at a time


def test_new_request_replaces_the_pending_one(graph, bridge, qwen):
    for i in range(6):
        graph.camera(i)
    graph.hold("vlm")
    graph.mission_request(stamp(1), 1)  # in flight
    graph.mission_request(stamp(2), 2)  # pending
    graph.mission_request(stamp(3), 3)  # replaces 2
    assert graph.sent.count(("bridge", "vlm_text")) == 1
    assert bridge.counts["pending_replaced"] == 1
    graph.release("vlm")
    got = [(md["tonav_request"], md["timestamp"], len(m)) for m, md in graph.mission_got]
    assert got == [(1, stamp(1), W * H), (3, stamp(3), W * H)]
    assert [p[1]["tonav_request"] for p in qwen.prompts] == [1, 3]
    np.testing.assert_array_equal(qwen.seen[1], frame_pixels(stamp(3), W, H))
    assert bridge.in_flight is None and bridge.pending is None


def test_pending_request_starts_after_an_empty_answer(graph, bridge, qwen):
    graph.camera(0)
    graph.camera(1)
    qwen.answer = lambda image, texts: "no idea"
    graph.hold("vlm")
    graph.mission_request(stamp(0), 1)
    graph.mission_request(stamp(1), 2)
    graph.release("vlm")
    assert [(md["tonav_request"], md[REASON_KEY]) for _, md in graph.mission_got] == [
        (1, "vlm_answer_not_json"),
        (2, "vlm_answer_not_json"),
    ]


def test_timeout_answers_empty_and_drops_the_late_answer(graph, bridge, qwen, clock):
    graph.camera(0)
    graph.camera(1)
    graph.hold("vlm")
    graph.mission_request(stamp(0), 1)
    graph.mission_request(stamp(1), 2)  # pending behind 1
    clock.t += 31.0
    graph.camera(2)  # any input lets the bridge see the time
    assert [(md["tonav_request"], md[REASON_KEY]) for _, md in graph.mission_got] == [(1, "timeout_vlm")]
    assert graph.sent.count(("bridge", "vlm_text")) == 2  # request 2 started
    graph.release("vlm")  # the VLM answers 1 (late), then 2
    assert bridge.counts["vlm_stale"] == 1
    got = [(md["tonav_request"], md["timestamp"], len(m)) for m, md in graph.mission_got]
    assert got == [(1, stamp(0), 0), (2, stamp(1), W * H)]


def test_timeout_at_sam2(graph, bridge, clock):
    graph.camera(0)
    graph.hold("sam2")
    graph.mission_request(stamp(0), 1)
    clock.t += 31.0
    graph.camera(1)
    assert graph.mission_got[0][1][REASON_KEY] == "timeout_sam2"
    graph.release("sam2")
    assert len(graph.mission_got) == 1
    assert bridge.counts["sam2_unexpected"] == 1


# ---------------------------------------------------------------------- SAM2 answers


def start_at_sam2(bridge, clock, request_id=5):
    bridge.handle("image", *realsense_frame(stamp(0), W, H))
    *_, text_out = dispatch(bridge, clock, stamp(0), request_id)
    out = bridge.handle("text", *vlm_answer(text_out, qwen_reply([BOX])))
    return dict(out[0][2])  # the boxes metadata, which dora-sam2 copies


def test_sam2_empty_untyped_answer_becomes_empty_boolean(bridge, clock):
    start_at_sam2(bridge, clock)
    # dora-sam2's answer to empty boxes: pa.array([]) (null type) with only `primitive`.
    out = bridge.handle("masks", pa.array([]), {"primitive": "masks"})
    assert len(out) == 1
    output_id, masks, metadata = out[0]
    assert output_id == "masks" and masks.type == pa.bool_() and len(masks) == 0
    assert metadata["timestamp"] == stamp(0) and metadata["tonav_request"] == 5
    assert (metadata["width"], metadata["height"]) == (W, H)


def test_sam2_uint8_masks_become_boolean(bridge, clock):
    md = start_at_sam2(bridge, clock)
    values = np.zeros(W * H, dtype=np.uint8)
    values[7] = 1
    out = bridge.handle("masks", pa.array(values), dict(md, width=W, height=H, primitive="masks"))
    masks = out[0][1]
    assert masks.type == pa.bool_()
    assert masks.to_numpy(zero_copy_only=False).nonzero()[0].tolist() == [7]


@pytest.mark.parametrize(
    ("value", "extra", "reason"),
    [
        (pa.array(np.zeros(W * H, dtype=np.float32)), {}, "sam2_masks_bad_type"),
        (pa.array(np.zeros(W * H + 1, dtype=bool)), {}, "sam2_masks_bad_length"),
        (pa.array(np.zeros(W * H, dtype=bool)), {"width": H, "height": W}, "sam2_size_mismatch"),
        (pa.array(np.zeros(W * H, dtype=bool)), {"timestamp": stamp(3)}, "sam2_stamp_mismatch"),
        (None, {}, "sam2_masks_bad_type"),
    ],
)
def test_malformed_sam2_answer_answers_empty(bridge, clock, value, extra, reason):
    md = start_at_sam2(bridge, clock)
    out = bridge.handle("masks", value, dict(md, **extra))
    assert len(out) == 1
    assert_empty_answer(out[0], stamp(0), 5, reason)
    assert bridge.in_flight is None


def test_answers_without_a_request_are_dropped(bridge):
    assert bridge.handle("text", pa.array([qwen_reply([BOX])]), {"image_id": "image"}) == []
    assert bridge.handle("masks", pa.array(np.zeros(W * H, dtype=bool)), {}) == []
    assert bridge.counts["vlm_unexpected"] == 1 and bridge.counts["sam2_unexpected"] == 1


def test_answer_without_job_key_is_taken_for_the_request_in_flight(bridge, clock):
    md = start_at_sam2(bridge, clock)
    md.pop(JOB_KEY)
    out = bridge.handle("masks", pa.array(np.ones(W * H, dtype=bool)), md)
    assert out[0][2]["timestamp"] == stamp(0) and len(out[0][1]) == W * H


def test_request_without_tonav_request_gets_an_answer_without_it(graph, bridge):
    graph.camera(0)
    value, md = request(stamp(0), 1)
    del md["tonav_request"]
    graph.send("mission", "mask_request", value, md)
    graph.pump()
    masks, metadata = graph.mission_got[0]
    assert "tonav_request" not in metadata and metadata["timestamp"] == stamp(0) and len(masks) == W * H


# ---------------------------------------------------------------------- malformed inputs


@pytest.mark.parametrize(
    ("value", "metadata", "reason"),
    [
        # dora gives a receiver the HLC time as a datetime when the sender set no timestamp.
        (
            realsense_frame(stamp(0), W, H)[0],
            dict(realsense_frame(stamp(0), W, H)[1], timestamp=datetime.datetime.now(datetime.UTC)),
            "image_without_integer_timestamp",
        ),
        (realsense_frame(stamp(0), W, H)[0], {"encoding": "rgb8", "width": W, "height": H}, "image_without_integer_timestamp"),
        (realsense_frame(stamp(0), W, H)[0], dict(realsense_frame(stamp(0), W, H)[1], width=W + 1), "image_size_mismatch"),
        (realsense_frame(stamp(0), W, H)[0], dict(realsense_frame(stamp(0), W, H)[1], encoding="mono16"), "image_bad_encoding"),
        (pa.array(np.zeros(W * H, dtype=np.uint16)), dict(realsense_frame(stamp(0), W, H)[1]), "image_not_uint8"),
        (realsense_frame(stamp(0), W, H)[0], dict(realsense_frame(stamp(0), W, H)[1], height=None), "image_without_size"),
    ],
)
def test_malformed_frames_are_counted_not_cached(bridge, value, metadata, reason):
    assert bridge.handle("image", value, metadata) == []
    assert bridge.counts[reason] == 1
    assert not bridge.frames


def test_request_without_integer_timestamp(bridge):
    value, md = request(stamp(0), 1)
    md["timestamp"] = datetime.datetime.now(datetime.UTC)
    out = bridge.handle("mask_request", value, md)
    assert out[0][2][REASON_KEY] == "request_without_timestamp"
    assert bridge.counts["request_without_integer_timestamp"] == 1


def test_unknown_inputs_and_garbage_never_raise(bridge, caplog):
    assert bridge.handle("depth", pa.array(np.zeros(4, dtype=np.uint16)), {}) == []
    assert bridge.handle("depth", pa.array(np.zeros(4, dtype=np.uint16)), {}) == []
    assert bridge.counts["unknown_input"] == 2
    assert "unknown_input" in caplog.text
    for input_id in ("image", "mask_request", "text", "masks"):
        for value in (None, 3, {"a": 1}, pa.array([None]), pa.array([], type=pa.string())):
            for metadata in (None, {}, {"timestamp": "x", "width": -1}):
                bridge.handle(input_id, value, metadata)
    assert bridge.counts["internal_error"] == 0


def test_handle_swallows_internal_errors(bridge, monkeypatch):
    def boom(*args):
        raise KeyError("boom")

    monkeypatch.setattr(bridge, "on_image", boom)
    assert bridge.handle("image", pa.array([1]), {}) == []
    assert bridge.counts["internal_error"] == 1


# ---------------------------------------------------------------------- the dora loop


class RecordingNode:
    def __init__(self, events):
        self.events = list(events)
        self.sent: list[tuple[str, Any, dict]] = []

    def __iter__(self):
        return iter(self.events)

    def send_output(self, output_id, data, metadata=None):
        self.sent.append((output_id, data, metadata))


def test_run_loop_sends_outputs_in_order():
    times = iter(range(100))
    bridge = MaskBridge(clock=lambda: 0.1 * next(times))
    image, image_md = realsense_frame(stamp(0), W, H)
    req, req_md = request(stamp(0), 1)
    node = RecordingNode(
        [
            {"type": "INPUT", "id": "image", "value": image, "metadata": image_md},
            {"type": "INPUT", "id": "mask_request", "value": req, "metadata": req_md},
            {"type": "INPUT_CLOSED", "id": "image"},
            {"type": "INPUT", "id": "tick", "value": pa.array([0], type=pa.uint64()), "metadata": {}},
            {"type": "ERROR", "error": "test"},
            {"type": "STOP", "id": "ALL_INPUTS_CLOSED"},
            {"type": "INPUT", "id": "mask_request", "value": req, "metadata": req_md},  # after STOP
        ]
    )
    run(node, bridge)
    assert [s[0] for s in node.sent] == ["vlm_image", "sam2_image", "vlm_text"]


def test_run_loop_with_doras_mock_node(clock):
    from dora.testing import MockNode

    bridge = MaskBridge(clock=clock)
    image, image_md = realsense_frame(stamp(0), W, H)
    req, req_md = request(stamp(5), 1)  # never arrives: empty answer after the wait
    node = MockNode(
        [
            {"type": "INPUT", "id": "image", "value": image, "metadata": image_md},
            {"type": "INPUT", "id": "mask_request", "value": req, "metadata": req_md},
            {"type": "INPUT", "id": "image", "value": realsense_frame(stamp(6), W, H)[0],
             "metadata": realsense_frame(stamp(6), W, H)[1]},
        ]
    )
    run(node, bridge)
    assert list(node.outputs) == ["masks"]
    assert len(node.outputs["masks"][0]) == 0


# ---------------------------------------------------------------------- the YAML files


def load(path: Path) -> dict[str, dict]:
    return {n["id"]: n for n in yaml.safe_load(path.read_text())["nodes"]}


def source_of(mapping):
    return mapping["source"] if isinstance(mapping, dict) else mapping


def test_robot_yml_wiring():
    nodes = load(ROBOT_YML)
    assert set(nodes) == {"camera", "bridge", "vlm", "sam2", "mission"}
    cam = nodes["camera"]
    assert cam["path"] == "dora-pyrealsense" and "dora-pyrealsense==0.5.0" in cam["build"]
    assert cam["env"] == {"IMAGE_WIDTH": 640, "IMAGE_HEIGHT": 480, "ENCODING": "rgb8"}
    assert cam["inputs"]["tick"] == "dora/timer/millis/33"
    # The hub nodes cache frames under their input id, which the bridge's image_id names.
    assert {k: source_of(v) for k, v in nodes["vlm"]["inputs"].items()} == {
        "image": "bridge/vlm_image",
        "text": "bridge/vlm_text",
    }
    assert {k: source_of(v) for k, v in nodes["sam2"]["inputs"].items()} == {
        "image": "bridge/sam2_image",
        "boxes2d": "bridge/boxes2d",
    }
    assert {k: source_of(v) for k, v in nodes["bridge"]["inputs"].items()} == {
        "image": "camera/image",
        "mask_request": "mission/mask_request",
        "text": "vlm/text",
        "masks": "sam2/masks",
        "tick": "dora/timer/millis/10",
    }
    assert set(nodes["bridge"]["outputs"]) == {"vlm_image", "vlm_text", "sam2_image", "boxes2d", "masks"}
    mission = nodes["mission"]
    assert mission["path"] == "../target/release/tonav-dora-mission"
    assert mission["args"].split() == [
        "--robot", "--scenario", "../tonav-sim/scenarios/drawer.toml",
        "--arm", "can0", "--base", "go2", "--report", "mission-report.json",
    ]
    assert mission["inputs"]["image"] == {"source": "camera/image", "queue_size": 1}
    assert mission["inputs"]["depth"] == {"source": "camera/depth", "queue_size": 1}
    assert mission["inputs"]["masks"] == "bridge/masks"
    assert mission["outputs"] == ["mask_request"]
    assert (DATAFLOWS / nodes["bridge"]["path"]).is_file()
    assert (DATAFLOWS / "../tonav-sim/scenarios/drawer.toml").is_file()
    # The resize ratio the bridge undoes is the VLM's.
    assert nodes["bridge"]["env"]["IMAGE_RESIZE_RATIO"] == nodes["vlm"]["env"]["IMAGE_RESIZE_RATIO"]


def test_two_machines_yml_is_the_same_graph_deployed():
    one, two = load(ROBOT_YML), load(TWO_MACHINES_YML)
    assert set(one) == set(two)
    machines = {"camera": "robot", "mission": "robot", "bridge": "gpu", "vlm": "gpu", "sam2": "gpu"}
    for node_id, node in two.items():
        assert node["deploy"] == {"machine": machines[node_id], "working_dir": "/opt/tonav"}
        assert "_unstable_deploy" not in node
        ref = one[node_id]
        assert node.get("inputs") == ref.get("inputs"), node_id
        assert node.get("outputs") == ref.get("outputs"), node_id
        assert node.get("build") == ref.get("build"), node_id
        if "/" in ref["path"]:
            assert node["path"].startswith("/opt/tonav/")
            assert (DATAFLOWS / ref["path"]).resolve() == (DATAFLOWS.parent / node["path"].removeprefix("/opt/tonav/")).resolve()
        else:
            assert node["path"] == ref["path"]  # hub executables, found on PATH
    assert "/opt/tonav/tonav-sim/scenarios/drawer.toml" in two["mission"]["args"]
    for arg in two["mission"]["args"].split():
        assert not arg.startswith(".."), arg


def dora_cli() -> str | None:
    beside = Path(sys.executable).with_name("dora")
    return str(beside) if beside.exists() else shutil.which("dora")


@pytest.mark.parametrize("path", [ROBOT_YML, TWO_MACHINES_YML], ids=lambda p: p.name)
def test_dora_validate(path):
    cli = dora_cli()
    if cli is None:
        pytest.skip("the dora CLI (pip install dora-rs-cli==1.1.0) is not installed")
    result = subprocess.run([cli, "validate", str(path)], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "Input/output wiring OK." in result.stdout


# ---------------------------------------------------------------------- under dora run


FAKE_CAMERA = """
import sys, time
sys.path.insert(0, {nodes!r})
from dora import Node
from hub_fakes import realsense_frame
node = Node()
n = 0
for event in node:
    if event["type"] != "INPUT" or event["id"] == "done":
        break
    value, metadata = realsense_frame(time.time_ns(), {w}, {h}, "rgb8", event["metadata"])
    node.send_output("image", value, metadata)
    n += 1
    if n >= 1500:
        break
"""

# Sends a request for the frame it just got and one for a stamp no frame has (answered
# empty); again every 25 frames until both kinds are answered (under load dora drops a
# slow node's inputs, mask requests included, when its ingress channel is full).
FAKE_MISSION = """
import json
import pyarrow as pa
from dora import Node
node = Node()
frames, first, last_round = 0, None, None
requests, answers = {{}}, []
for event in node:
    if event["type"] != "INPUT":
        continue
    if event["id"] == "image":
        frames += 1
        stamp = event["metadata"]["timestamp"]
        first = stamp if first is None else first
        if frames >= 10 and (last_round is None or frames - last_round >= 25) and len(requests) < 20:
            last_round = frames
            for kind, ts in (("frame", stamp), ("bogus", first + 1)):
                rid = len(requests) + 1
                requests[rid] = {{"kind": kind, "stamp": ts}}
                md = {{"timestamp": ts, "image_id": "image", "width": {w}, "height": {h}, "tonav_request": rid}}
                node.send_output("mask_request", pa.array(["the drawer"]), md)
    elif event["id"] == "masks":
        md = event["metadata"]
        answers.append({{"tonav_request": md.get("tonav_request"), "timestamp": md.get("timestamp"),
                        "n": len(event["value"]), "type": str(event["value"].type),
                        "width": md.get("width"), "height": md.get("height")}})
        kinds = {{requests[a["tonav_request"]]["kind"] for a in answers if a["tonav_request"] in requests}}
        if kinds == {{"frame", "bogus"}} and any(a["n"] > 0 for a in answers):
            break
node.send_output("done", pa.array([True]))
json.dump({{"requests": requests, "answers": answers, "frames": frames}}, open({result!r}, "w"))
"""


def test_end_to_end_under_dora_run(tmp_path):
    """robot.yml's graph under `dora run`: the real bridge, the hub nodes' stand-ins
    (hub_fakes.py as dora nodes), a camera sending pyrealsense's messages and a mission
    asking for masks."""
    cli = dora_cli()
    if cli is None:
        pytest.skip("the dora CLI (pip install dora-rs-cli==1.1.0) is not installed")
    result = tmp_path / "result.json"
    (tmp_path / "camera.py").write_text(FAKE_CAMERA.format(nodes=str(HERE), w=W, h=H))
    (tmp_path / "mission.py").write_text(FAKE_MISSION.format(w=W, h=H, result=str(result)))
    descriptor = load(ROBOT_YML)
    descriptor["camera"] = {
        "id": "camera",
        "path": "camera.py",
        "inputs": {"tick": "dora/timer/millis/20", "done": "mission/done"},
        "outputs": ["image"],
    }
    mission = {k: v for k, v in descriptor["mission"].items() if k != "args"}
    mission["path"] = "mission.py"
    mission["inputs"] = {"image": mission["inputs"]["image"], "masks": "bridge/masks"}
    mission["outputs"] = ["mask_request", "done"]
    descriptor["mission"] = mission
    descriptor["bridge"] = dict(descriptor["bridge"], path=str(HERE / "tonav_mask_bridge.py"))
    for node_id, kind, reply in (("vlm", "qwen", qwen_reply([BOX])), ("sam2", "sam2", "")):
        node = {k: v for k, v in descriptor[node_id].items() if k != "build"}
        node["path"] = str(HERE / "hub_fakes.py")
        node["args"] = kind
        node["inputs"] = dict(node["inputs"], done="mission/done")
        node["env"] = dict(node.get("env") or {}, FAKE_QWEN_REPLY=reply)
        descriptor[node_id] = node
    (tmp_path / "flow.yml").write_text(yaml.safe_dump({"nodes": list(descriptor.values())}, sort_keys=False))
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    proc = subprocess.run(
        [cli, "run", "flow.yml", "--exit-when-nodes-finish", "--stop-after", "90s"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=150,
        env=env,
    )
    (tmp_path / "dora.log").write_text(proc.stdout + proc.stderr)
    assert result.exists(), proc.stdout[-4000:] + proc.stderr[-4000:]
    got = json.loads(result.read_text())
    requests = {int(k): v for k, v in got["requests"].items()}
    assert got["answers"], f"no answer to {len(requests)} requests; dora log: {tmp_path / 'dora.log'}"
    for answer in got["answers"]:
        req = requests[answer["tonav_request"]]
        # Every answer carries its request's capture stamp, Boolean, the frame's size.
        assert answer["timestamp"] == req["stamp"], answer
        assert (answer["type"], answer["width"], answer["height"]) == ("bool", W, H), answer
        if req["kind"] == "bogus":
            assert answer["n"] == 0, answer
        else:
            assert answer["n"] in (0, W * H), answer
    assert any(a["n"] == W * H for a in got["answers"]), got["answers"]
    assert any(requests[a["tonav_request"]]["kind"] == "bogus" for a in got["answers"])
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
