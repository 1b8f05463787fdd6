"""Stand-ins for the dora-hub nodes, for the bridge's contract tests (not for the robot).

Each reproduces the message handling of the hub node's v0.5.0 ``main.py`` (dora-rs/dora-hub
@8c31f84, ``node-hub/<node>/``) line for line where messages are concerned, with the model
replaced by a plain function:

- ``realsense_frame``: ``dora-pyrealsense``'s ``image`` message (flat UInt8, the tick's
  metadata plus ``encoding``, ``width``, ``height``, ``resolution`` = [int(ppx), int(ppy)],
  ``focal_length`` = [int(fx), int(fy)], ``timestamp`` = Integer Unix ns).
- ``FakeQwen``: ``dora-qwen2-5-vl``: caches frames under the *input id* of any input whose
  id contains ``image``; on an input whose id contains ``text`` it answers one string, with
  the text's metadata copied plus ``image_id`` (or ``"all"``) and ``primitive: "text"``.
- ``FakeSam2``: ``dora-sam2``: caches frames the same way; on ``boxes2d`` it raises
  unless ``encoding == "xyxy"``, looks the frame up by ``image_id`` (KeyError otherwise),
  and answers a flat Boolean N·H·W array (one H×W mask per box; the hub squeezes a single
  box's mask to H×W, which flattens the same), with the boxes metadata copied plus
  ``image_id``, ``width``, ``height``, ``primitive: "masks"``. Empty boxes get an untyped
  ``pa.array([])`` with only ``{"primitive": "masks"}``, as in the hub.

Run as a script (``python hub_fakes.py qwen|sam2``, the fake VLM's reply in env
``FAKE_QWEN_REPLY``) it is a dora node (until its input ``done``), used by the end-to-end
test under ``dora run``.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable
from typing import Any

import numpy as np
import pyarrow as pa

Output = tuple[str, pa.Array, dict[str, Any]]

# What dora-pyrealsense reads from a D435 at 640x480 (ints, as the hub node truncates them).
D435_PRINCIPAL_POINT = [321, 239]
D435_FOCAL_LENGTH = [615, 615]


def frame_pixels(stamp: int, width: int, height: int) -> np.ndarray:
    """H×W×3 UInt8 pixels unique to `stamp` (so a test can tell frames apart)."""
    rng = np.random.default_rng(stamp % (2**32))
    return rng.integers(0, 256, size=(height, width, 3), dtype=np.uint8)


def realsense_frame(
    stamp: int,
    width: int = 640,
    height: int = 480,
    encoding: str = "rgb8",
    tick_metadata: dict[str, Any] | None = None,
) -> tuple[pa.Array, dict[str, Any]]:
    """dora-pyrealsense's `image` output for a frame stamped `stamp` (rgb8 or bgr8)."""
    frame = frame_pixels(stamp, width, height)
    metadata = dict(tick_metadata or {})
    metadata["encoding"] = encoding
    metadata["width"] = int(frame.shape[1])
    metadata["height"] = int(frame.shape[0])
    if encoding == "bgr8":
        frame = frame[:, :, ::-1]
    storage = pa.array(np.ascontiguousarray(frame).ravel())
    metadata["resolution"] = list(D435_PRINCIPAL_POINT)
    metadata["focal_length"] = list(D435_FOCAL_LENGTH)
    metadata["timestamp"] = stamp
    return storage, metadata


def _decode(storage: pa.Array, metadata: dict[str, Any]) -> np.ndarray:
    """As the hub nodes do: rgb8/bgr8 -> H×W×3 RGB; anything else raises."""
    encoding = metadata["encoding"]
    width = metadata["width"]
    height = metadata["height"]
    if encoding == "bgr8":
        return storage.to_numpy().astype(np.uint8).reshape((height, width, 3))[:, :, ::-1]
    if encoding == "rgb8":
        return storage.to_numpy().astype(np.uint8).reshape((height, width, 3))
    raise RuntimeError(f"Unsupported image encoding: {encoding}")


class _CachesImages:
    """What both hub nodes do first: any input whose id contains "image" is decoded
    and kept under that id."""

    frames: dict[str, np.ndarray]

    def _cached(self, event_id: str, value: pa.Array, metadata: dict[str, Any]) -> bool:
        if "image" not in event_id:
            return False
        self.frames[event_id] = _decode(value, metadata)
        return True


class FakeQwen(_CachesImages):
    """dora-qwen2-5-vl's message handling; `answer(image_rgb, texts) -> str` is the model."""

    def __init__(self, answer: Callable[[np.ndarray, list[str]], str]) -> None:
        self.answer = answer
        self.frames: dict[str, np.ndarray] = {}
        self.prompts: list[tuple[list[str], dict[str, Any]]] = []
        self.seen: list[np.ndarray] = []

    def on_input(self, event_id: str, value: pa.Array, metadata: dict[str, Any]) -> list[Output]:
        metadata = dict(metadata)
        if self._cached(event_id, value, metadata):
            return []
        if "text" in event_id:
            texts = value.to_pylist()
            image_id = metadata.get("image_id", None)
            # generate(): frames[image_id] if an image_id was given, else every frame.
            images = [self.frames[image_id]] if image_id is not None else list(self.frames.values())
            self.prompts.append((texts, metadata))
            self.seen.append(images[0].copy())
            response = self.answer(images[0], texts)
            metadata["image_id"] = image_id if image_id is not None else "all"
            metadata["primitive"] = "text"
            return [("text", pa.array([response]), metadata)]
        return []


def box_masks(boxes: np.ndarray, width: int, height: int) -> np.ndarray:
    """The fake model: each box's mask is the box's pixels (N×H×W Boolean)."""
    masks = np.zeros((len(boxes), height, width), dtype=bool)
    for i, (x1, y1, x2, y2) in enumerate(boxes):
        masks[i, int(y1) : int(y2), int(x1) : int(x2)] = True
    return masks


class FakeSam2(_CachesImages):
    """dora-sam2's message handling; `model(image_rgb, boxes N×4) -> N×H×W bool` is SAM2."""

    def __init__(self, model: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None) -> None:
        self.model = model or (lambda image, boxes: box_masks(boxes, image.shape[1], image.shape[0]))
        self.frames: dict[str, np.ndarray] = {}
        self.segmented: list[tuple[np.ndarray, np.ndarray]] = []

    def on_input(self, event_id: str, value: pa.Array, metadata: dict[str, Any]) -> list[Output]:
        metadata = dict(metadata)
        if self._cached(event_id, value, metadata):
            return []
        if "boxes2d" in event_id:
            if len(value) == 0:
                return [("masks", pa.array([]), {"primitive": "masks"})]
            boxes2d = value.to_numpy()
            encoding = metadata["encoding"]
            if encoding != "xyxy":
                raise RuntimeError(f"Unsupported boxes2d encoding: {encoding}")
            boxes2d = boxes2d.reshape(-1, 4)
            image_id = metadata["image_id"]
            frame = self.frames[image_id]
            masks = self.model(frame, boxes2d)
            self.segmented.append((frame.copy(), boxes2d.copy()))
            if len(masks) == 1:
                masks = masks[0]
            metadata["image_id"] = image_id
            metadata["width"] = frame.shape[1]
            metadata["height"] = frame.shape[0]
            metadata["primitive"] = "masks"
            return [("masks", pa.array(masks.ravel()), metadata)]
        return []


def qwen_reply(boxes: list[list[int]], label: str = "drawer") -> str:
    """A Qwen2.5-VL grounding answer as it comes: a ```json fenced list of bbox_2d items."""
    items = ",\n".join(
        "\t" + json.dumps({"bbox_2d": box, "label": label}) for box in boxes
    )
    return f"```json\n[\n{items}\n]\n```"


def _dora_main(kind: str, reply: str) -> None:  # pragma: no cover - run under dora
    from dora import Node

    node = Node()
    fake: FakeQwen | FakeSam2 = FakeQwen(lambda image, texts: reply) if kind == "qwen" else FakeSam2()
    for event in node:
        if event["type"] != "INPUT" or event["id"] == "done":
            break
        for output_id, array, metadata in fake.on_input(event["id"], event["value"], event["metadata"]):
            node.send_output(output_id, array, metadata)


if __name__ == "__main__":  # pragma: no cover
    _dora_main(sys.argv[1], os.environ.get("FAKE_QWEN_REPLY", ""))
