"""tonav-mask-bridge: the mission's mask requests through the dora-hub VLM and SAM2 nodes.

The mission node (``tonav-dora-mission``) asks for a segmentation of *one* camera frame,
named by its capture stamp, with a text query (``mask_request``), and expects the answer
(``masks``) to carry that stamp back. The hub chain ``dora-qwen2-5-vl`` (text -> boxes
as JSON text) -> ``dora-sam2`` (boxes -> Boolean masks) does not keep it: both hub nodes
segment whatever frame they received last on their ``image`` input, and ``dora-qwen2-5-vl``
answers with plain text. This node sits between them:

- ``image`` (from ``dora-pyrealsense``): keeps the last frames (``TONAV_BRIDGE_CACHE_FRAMES``,
  default 30, one second at 30 fps) by their ``timestamp`` (Integer, Unix ns).
- ``mask_request`` (from the mission): a Utf8 query; metadata ``timestamp`` (the capture
  stamp of the frame to segment), ``image_id``, ``width``, ``height``, ``tonav_request``.
  The frame with exactly that stamp is sent to the VLM (``vlm_image``) and to SAM2
  (``sam2_image``), metadata as the camera sent it; then, ``TONAV_BRIDGE_ORDER_DELAY_S``
  later, the prompt ``"Output the bounding box of the {query}."`` (``vlm_text``). One
  request is in flight at a time; a request that comes while one is in flight waits as
  the *pending* one, and a newer one replaces it (the replaced one is never answered).
- ``text`` (the VLM's answer): the boxes are parsed (``json`` fences stripped, as the
  hub's ``examples/so100-remote/parse_bbox.py`` does; scaled by ``int(1 /
  IMAGE_RESIZE_RATIO)`` like that example) and sent to SAM2 as ``boxes2d`` (flat Int64
  xyxy, ``encoding: "xyxy"``, ``image_id: "image"``, the capture stamp,
  ``tonav_request``, ``width``, ``height``); SAM2 already holds the request's frame.
- ``masks`` (SAM2's answer, Boolean N·H·W with our boxes metadata copied): forwarded to
  the mission as ``masks`` with ``timestamp``, ``tonav_request``, ``width``, ``height``
  set from the request.
- ``tick`` (a dora timer, e.g. every 10 ms): sends held prompts and answers timed-out
  requests; any other input does that too.

Why the frames go out first and the prompt later: dora 1.1 keeps the order of the
messages on *one* input, not across inputs (dora-node-api 1.1.0, ``ZERO_COPY_THRESHOLD``:
a message of 4 KiB or more goes over zenoh shared memory, a smaller one over a heap put,
and the receiver merges them by arrival). Both hub nodes answer a prompt/boxes message
with whatever frame they last got on their ``image`` input (and die on a KeyError if they
have none yet), so a prompt that overtakes its frame is answered for the wrong frame.
Under ``dora run`` on one host, a 10 kB ``sam2_image`` sent just before a 32 B
``boxes2d`` was overtaken by it (``test_end_to_end_under_dora_run``, before this
ordering). The frame is therefore sent to SAM2 when the request starts, a whole VLM answer
before its boxes, and the prompt is held ``TONAV_BRIDGE_ORDER_DELAY_S`` (default 0.05 s)
after the frame. That makes the order a matter of latency, not a guarantee: keep the
bridge on the machine of both hub nodes.

Every failure (no frame with that stamp, an unparsable VLM answer, no boxes, a
malformed SAM2 answer, a timeout) answers the mission with an *empty* Boolean mask array
(N = 0: not found) and the request's metadata plus ``tonav_empty_reason``; nothing here
raises on a message. Unknown inputs and malformed messages are counted under a named
reason (``MaskBridge.counts``) and logged (the first of each reason as a warning).

Hub answers are matched to requests by ``tonav_bridge_job`` (Integer), which this node puts
into the metadata of ``vlm_text`` and ``boxes2d``: both hub nodes copy the metadata of that
input into their answer (``dora-qwen2-5-vl`` and ``dora-sam2`` v0.5.0 ``main.py``). An
answer without it is taken for the request in flight; an answer naming another job (a
request that timed out) is dropped.

Environment: ``IMAGE_RESIZE_RATIO`` (as given to ``dora-qwen2-5-vl``; default unset = 1),
``TONAV_BRIDGE_CACHE_FRAMES`` (30), ``TONAV_BRIDGE_TIMEOUT_S`` (30: a request in flight
longer is answered empty), ``TONAV_BRIDGE_EARLY_WAIT_S`` (0.5: a request for a stamp newer
than every cached frame waits this long for that frame, which can come after the request
since inputs are not ordered with each other; 0 answers it empty at once),
``TONAV_BRIDGE_ORDER_DELAY_S`` (0.05, see above), ``TONAV_BRIDGE_LOG_LEVEL`` (INFO).

Deps: ``dora-rs==1.1.0``, ``pyarrow``, ``numpy``; Python >= 3.11.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import time
from collections import Counter, OrderedDict
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pyarrow as pa

LOG = logging.getLogger("tonav_mask_bridge")

# Input ids (as in the dataflow YAML).
IN_IMAGE = "image"
IN_MASK_REQUEST = "mask_request"
IN_TEXT = "text"
IN_MASKS = "masks"
IN_TICK = "tick"

# Output ids.
OUT_VLM_IMAGE = "vlm_image"
OUT_VLM_TEXT = "vlm_text"
OUT_SAM2_IMAGE = "sam2_image"
OUT_BOXES2D = "boxes2d"
OUT_MASKS = "masks"

# The input id under which both hub nodes cache the frame we send them (the YAML maps
# bridge/vlm_image and bridge/sam2_image to their input `image`); their `image_id`
# metadata must name it.
HUB_IMAGE_ID = "image"

# Metadata key this node adds to match hub answers to requests.
JOB_KEY = "tonav_bridge_job"
# Metadata key of an empty answer that says why it is empty.
REASON_KEY = "tonav_empty_reason"

RAW_ENCODINGS = ("rgb8", "bgr8")
# Accepted by both hub nodes (cv2.imdecode); passed through without a size check.
CODED_ENCODINGS = ("jpeg", "jpg", "jpe", "bmp", "webp", "png")

PROMPT = "Output the bounding box of the {query}."

Output = tuple[str, pa.Array, dict[str, Any]]


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _positive_int(value: Any) -> int | None:
    if _is_int(value) and int(value) > 0:
        return int(value)
    return None


def _plain(metadata: Mapping[str, Any] | None) -> dict[str, Any]:
    return dict(metadata) if metadata is not None else {}


@dataclass
class Frame:
    """A cached camera frame: its own copy of the pixels and the camera's metadata."""

    stamp: int
    data: np.ndarray
    metadata: dict[str, Any]
    width: int
    height: int

    def array(self) -> pa.Array:
        """The frame as the camera sent it (flat UInt8)."""
        return pa.array(self.data, type=pa.uint8())


@dataclass
class Job:
    """One mask request of the mission."""

    job: int
    query: str
    stamp: int
    request_metadata: dict[str, Any]
    frame: Frame | None = None
    stage: str = "new"  # "early" (waiting for its frame), "pending", "vlm", "sam2"
    since: float = 0.0  # clock at the last stage change
    prompt_due: float | None = None  # stage "vlm": when to send the held prompt; None: sent
    labels: list[str] = field(default_factory=list)

    @property
    def request_id(self) -> Any:
        """The mission's `tonav_request`, if it sent one."""
        return self.request_metadata.get("tonav_request")


class MaskBridge:
    """The bridge's logic, free of dora: `handle` takes one input and returns the outputs.

    Every method taking a message returns a list of ``(output_id, pyarrow array,
    metadata dict)`` in the order they must be sent.
    """

    def __init__(
        self,
        *,
        cache_frames: int = 30,
        resize_ratio: float | None = None,
        timeout_s: float = 30.0,
        early_wait_s: float = 0.5,
        order_delay_s: float = 0.05,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if cache_frames < 1:
            raise ValueError(f"cache_frames must be >= 1, got {cache_frames}")
        if resize_ratio is not None and not (0.0 < resize_ratio <= 1.0):
            raise ValueError(
                f"IMAGE_RESIZE_RATIO must be in (0, 1] (the hub scales boxes by "
                f"int(1 / ratio)), got {resize_ratio}"
            )
        if not (timeout_s > 0.0):
            raise ValueError(f"timeout_s must be > 0, got {timeout_s}")
        if not (early_wait_s >= 0.0):
            raise ValueError(f"early_wait_s must be >= 0, got {early_wait_s}")
        if not (0.0 <= order_delay_s < timeout_s):
            raise ValueError(f"order_delay_s must be in [0, timeout_s), got {order_delay_s}")
        self.cache_frames = cache_frames
        # As the hub's parse_bbox.py: boxes * int(1 / IMAGE_RESIZE_RATIO).
        self.box_scale = 1 if resize_ratio is None else int(1.0 / resize_ratio)
        if resize_ratio is not None and not math.isclose(1.0 / resize_ratio, self.box_scale):
            LOG.warning(
                "IMAGE_RESIZE_RATIO=%s: the boxes are scaled by int(1/ratio) = %d as the hub "
                "example does, not by %.4f; use a ratio of 1/n",
                resize_ratio,
                self.box_scale,
                1.0 / resize_ratio,
            )
        self.timeout_s = timeout_s
        self.early_wait_s = early_wait_s
        self.order_delay_s = order_delay_s
        self.clock = clock
        self.frames: OrderedDict[int, Frame] = OrderedDict()
        self.newest_stamp: int | None = None
        self.in_flight: Job | None = None
        self.pending: Job | None = None
        self.early: Job | None = None
        self.next_job = 1
        self.counts: Counter[str] = Counter()

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None, **kwargs: Any) -> MaskBridge:
        """Configured from the environment (see the module docs)."""
        env = os.environ if env is None else env
        ratio = env.get("IMAGE_RESIZE_RATIO", "").strip()
        return cls(
            cache_frames=int(env.get("TONAV_BRIDGE_CACHE_FRAMES", "30")),
            resize_ratio=float(ratio) if ratio else None,
            timeout_s=float(env.get("TONAV_BRIDGE_TIMEOUT_S", "30")),
            early_wait_s=float(env.get("TONAV_BRIDGE_EARLY_WAIT_S", "0.5")),
            order_delay_s=float(env.get("TONAV_BRIDGE_ORDER_DELAY_S", "0.05")),
            **kwargs,
        )

    # ------------------------------------------------------------------ bookkeeping

    def count(self, reason: str, message: str, *args: Any) -> None:
        """Counts `reason`; logs the first of each reason as a warning, the rest as debug."""
        self.counts[reason] += 1
        level = logging.WARNING if self.counts[reason] == 1 else logging.DEBUG
        LOG.log(level, "[%s #%d] " + message, reason, self.counts[reason], *args)

    def _empty_answer(self, job: Job, reason: str) -> Output:
        metadata = dict(job.request_metadata)
        metadata["timestamp"] = job.stamp
        if job.frame is not None:
            metadata["width"] = job.frame.width
            metadata["height"] = job.frame.height
        metadata[REASON_KEY] = reason
        metadata.pop(JOB_KEY, None)
        self.counts[f"answered_empty:{reason}"] += 1
        LOG.info(
            "request %s (stamp %d, %r): empty answer (%s)",
            job.request_id,
            job.stamp,
            job.query,
            reason,
        )
        return (OUT_MASKS, pa.array([], type=pa.bool_()), metadata)

    # ------------------------------------------------------------------ dispatch

    def handle(self, input_id: str, value: Any, metadata: Mapping[str, Any] | None) -> list[Output]:
        """One dora input; never raises."""
        try:
            outputs = self._on_time()
            if input_id == IN_TICK:
                pass
            elif input_id == IN_IMAGE:
                outputs += self.on_image(value, metadata)
            elif input_id == IN_MASK_REQUEST:
                outputs += self.on_mask_request(value, metadata)
            elif input_id == IN_TEXT:
                outputs += self.on_text(value, metadata)
            elif input_id == IN_MASKS:
                outputs += self.on_masks(value, metadata)
            else:
                self.count("unknown_input", "input %r is not one of this node's; ignored", input_id)
            return outputs
        except Exception:  # noqa: BLE001 - a message must never stop the node
            self.counts["internal_error"] += 1
            LOG.exception("internal error on input %r; message dropped", input_id)
            return []

    def wants_tick(self) -> bool:
        """Whether something waits on the clock (a held prompt, a timeout, an early request)."""
        return self.in_flight is not None or self.early is not None

    def _on_time(self) -> list[Output]:
        """Sends a held prompt that is due; answers (empty) a request in flight past the
        timeout and an early one past its wait."""
        now = self.clock()
        outputs: list[Output] = []
        if self.early is not None and now - self.early.since > self.early_wait_s:
            job, self.early = self.early, None
            self.count("frame_never_arrived", "no frame with stamp %d came within %.2f s", job.stamp, self.early_wait_s)
            outputs.append(self._empty_answer(job, "frame_never_arrived"))
        if self.in_flight is not None and now - self.in_flight.since > self.timeout_s:
            job, self.in_flight = self.in_flight, None
            self.count("timeout", "request %s: no %s answer after %.1f s", job.request_id, job.stage, self.timeout_s)
            outputs.append(self._empty_answer(job, f"timeout_{job.stage}"))
            outputs += self._start_pending()
        job = self.in_flight
        if job is not None and job.prompt_due is not None and now >= job.prompt_due:
            outputs.append(self._prompt(job))
        return outputs

    # ------------------------------------------------------------------ camera

    def on_image(self, value: Any, metadata: Mapping[str, Any] | None) -> list[Output]:
        """Caches a camera frame by its capture stamp."""
        metadata = _plain(metadata)
        stamp = metadata.get("timestamp")
        if not _is_int(stamp):
            self.count(
                "image_without_integer_timestamp",
                "camera frame without an Integer `timestamp` (got %s); not cached",
                type(stamp).__name__,
            )
            return []
        stamp = int(stamp)
        encoding = metadata.get("encoding")
        width = _positive_int(metadata.get("width"))
        height = _positive_int(metadata.get("height"))
        if width is None or height is None:
            self.count("image_without_size", "camera frame %d without Integer width/height; not cached", stamp)
            return []
        try:
            data = np.array(_to_numpy(value), dtype=np.uint8, copy=True).ravel()
        except (TypeError, ValueError, pa.ArrowException) as e:
            self.count("image_not_uint8", "camera frame %d is not a UInt8 array (%s); not cached", stamp, e)
            return []
        if encoding in RAW_ENCODINGS:
            if data.size != width * height * 3:
                self.count(
                    "image_size_mismatch",
                    "camera frame %d: %d bytes, not %d x %d x 3; not cached",
                    stamp,
                    data.size,
                    width,
                    height,
                )
                return []
        elif encoding not in CODED_ENCODINGS:
            self.count("image_bad_encoding", "camera frame %d: encoding %r is not rgb8/bgr8; not cached", stamp, encoding)
            return []
        # The copy is ours: holding the camera's shared-memory sample for a second would
        # keep it from being reused.
        frame = Frame(stamp=stamp, data=data, metadata=metadata, width=width, height=height)
        self.frames[stamp] = frame
        self.frames.move_to_end(stamp)
        while len(self.frames) > self.cache_frames:
            self.frames.popitem(last=False)
        if self.newest_stamp is None or stamp > self.newest_stamp:
            self.newest_stamp = stamp

        outputs: list[Output] = []
        if self.early is not None:
            if stamp == self.early.stamp:
                job, self.early = self.early, None
                outputs += self._accept(job, frame)
            elif stamp > self.early.stamp:
                job, self.early = self.early, None
                self.count(
                    "frame_never_arrived",
                    "request for stamp %d, but the camera went on to %d without it",
                    job.stamp,
                    stamp,
                )
                outputs.append(self._empty_answer(job, "frame_never_arrived"))
        return outputs

    # ------------------------------------------------------------------ mission

    def on_mask_request(self, value: Any, metadata: Mapping[str, Any] | None) -> list[Output]:
        """A mask request of the mission: find its frame, start it or keep it pending."""
        request_metadata = _plain(metadata)
        query = _first_string(value)
        stamp = request_metadata.get("timestamp")
        job = Job(
            job=self.next_job,
            query=(query or "").strip(),
            stamp=int(stamp) if _is_int(stamp) else 0,
            request_metadata=request_metadata,
            since=self.clock(),
        )
        self.next_job += 1
        if not _is_int(stamp):
            self.count(
                "request_without_integer_timestamp",
                "mask request %s without an Integer `timestamp` (got %s)",
                job.request_id,
                type(stamp).__name__,
            )
            # The mission will refuse an answer without its stamp, but say so anyway.
            return [self._empty_answer(job, "request_without_timestamp")]
        if not job.query:
            self.count("request_without_query", "mask request %s (stamp %d) has no query string", job.request_id, job.stamp)
            return [self._empty_answer(job, "empty_query")]

        frame = self.frames.get(job.stamp)
        if frame is None:
            if self.newest_stamp is None or job.stamp > self.newest_stamp:
                if self.early_wait_s > 0.0:
                    if self.early is not None:
                        self.count("early_request_replaced", "request %s replaced by %s", self.early.request_id, job.request_id)
                    job.stage = "early"
                    self.early = job
                    LOG.debug("request %s: frame %d not here yet; waiting", job.request_id, job.stamp)
                    return []
                reason = "frame_not_yet_received"
            elif self.frames and job.stamp < next(iter(self.frames)):
                reason = "frame_evicted"
            else:
                reason = "frame_unknown"
            self.count(
                reason,
                "mask request %s: no cached frame with stamp %d (cached: %d frames, %s..%s)",
                job.request_id,
                job.stamp,
                len(self.frames),
                next(iter(self.frames), None),
                self.newest_stamp,
            )
            return [self._empty_answer(job, reason)]
        return self._accept(job, frame)

    def _accept(self, job: Job, frame: Frame) -> list[Output]:
        job.frame = frame
        w, h = job.request_metadata.get("width"), job.request_metadata.get("height")
        if (w is not None and w != frame.width) or (h is not None and h != frame.height):
            self.count(
                "request_size_mismatch",
                "request %s says %sx%s, frame %d is %dx%d",
                job.request_id,
                w,
                h,
                frame.stamp,
                frame.width,
                frame.height,
            )
            return [self._empty_answer(job, "request_size_mismatch")]
        if self.in_flight is None:
            return self._start(job)
        if self.pending is not None:
            self.count(
                "pending_replaced",
                "request %s (stamp %d) replaced by %s (stamp %d) before it started; it gets no answer",
                self.pending.request_id,
                self.pending.stamp,
                job.request_id,
                job.stamp,
            )
        job.stage = "pending"
        job.since = self.clock()
        self.pending = job
        return []

    def _start(self, job: Job) -> list[Output]:
        """The frame to both hub nodes now, the prompt `order_delay_s` later (module docs)."""
        assert job.frame is not None
        job.stage = "vlm"
        job.since = self.clock()
        job.prompt_due = job.since + self.order_delay_s
        self.in_flight = job
        outputs = [
            (OUT_VLM_IMAGE, job.frame.array(), dict(job.frame.metadata)),
            (OUT_SAM2_IMAGE, job.frame.array(), dict(job.frame.metadata)),
        ]
        if self.order_delay_s == 0.0:
            outputs.append(self._prompt(job))
        return outputs

    def _prompt(self, job: Job) -> Output:
        job.prompt_due = None
        prompt = PROMPT.format(query=_noun_phrase(job.query))
        text_metadata: dict[str, Any] = {
            "image_id": HUB_IMAGE_ID,
            "timestamp": job.stamp,
            JOB_KEY: job.job,
        }
        if job.request_id is not None:
            text_metadata["tonav_request"] = job.request_id
        LOG.info("request %s (stamp %d): asking the VLM %r", job.request_id, job.stamp, prompt)
        return (OUT_VLM_TEXT, pa.array([prompt], type=pa.string()), text_metadata)

    def _start_pending(self) -> list[Output]:
        if self.in_flight is None and self.pending is not None:
            job, self.pending = self.pending, None
            return self._start(job)
        return []

    def _finish(self) -> list[Output]:
        self.in_flight = None
        return self._start_pending()

    def _answer_for(self, stage: str, metadata: dict[str, Any], what: str) -> Job | None:
        """The in-flight job an answer belongs to, or None (counted) if it is stale."""
        job = self.in_flight
        named = metadata.get(JOB_KEY)
        if job is None:
            self.count(f"{what}_unexpected", "%s answer with no request in flight (job %s); dropped", what, named)
            return None
        if _is_int(named) and int(named) != job.job:
            self.count(
                f"{what}_stale",
                "%s answer for job %s, in flight is job %d (request %s); dropped",
                what,
                named,
                job.job,
                job.request_id,
            )
            return None
        if job.stage != stage or job.prompt_due is not None:
            self.count(
                f"{what}_out_of_order",
                "%s answer while request %s is at %s%s; dropped",
                what,
                job.request_id,
                job.stage,
                " (prompt not sent yet)" if job.prompt_due is not None else "",
            )
            return None
        return job

    # ------------------------------------------------------------------ VLM

    def on_text(self, value: Any, metadata: Mapping[str, Any] | None) -> list[Output]:
        """The VLM's answer: parse the boxes and send them to SAM2 (which has the frame)."""
        metadata = _plain(metadata)
        job = self._answer_for("vlm", metadata, "vlm")
        if job is None:
            return []
        assert job.frame is not None
        text = _first_string(value)
        if text is None:
            self.count("vlm_answer_not_text", "VLM answer for request %s is not a string array", job.request_id)
            return [self._empty_answer(job, "vlm_answer_not_text"), *self._finish()]
        boxes, labels, reason = parse_boxes(text)
        if reason is not None:
            self.count(reason, "VLM answer for request %s: %s: %r", job.request_id, reason, text[:200])
            return [self._empty_answer(job, reason), *self._finish()]
        boxes = boxes * self.box_scale
        boxes, labels, dropped = clip_boxes(boxes, labels, job.frame.width, job.frame.height)
        if dropped:
            self.count("vlm_box_outside_image", "request %s: %d box(es) empty after clipping to the image", job.request_id, dropped)
        if len(boxes) == 0:
            return [self._empty_answer(job, "vlm_no_boxes"), *self._finish()]
        job.labels = labels
        job.stage = "sam2"
        job.since = self.clock()
        boxes_metadata: dict[str, Any] = {
            "encoding": "xyxy",
            "image_id": HUB_IMAGE_ID,
            "timestamp": job.stamp,
            "width": job.frame.width,
            "height": job.frame.height,
            JOB_KEY: job.job,
        }
        if job.request_id is not None:
            boxes_metadata["tonav_request"] = job.request_id
        LOG.info("request %s (stamp %d): %d box(es) %s -> SAM2", job.request_id, job.stamp, len(boxes), labels)
        return [(OUT_BOXES2D, pa.array(boxes.ravel(), type=pa.int64()), boxes_metadata)]

    # ------------------------------------------------------------------ SAM2

    def on_masks(self, value: Any, metadata: Mapping[str, Any] | None) -> list[Output]:
        """SAM2's answer: check it and forward it to the mission with the capture stamp."""
        metadata = _plain(metadata)
        job = self._answer_for("sam2", metadata, "sam2")
        if job is None:
            return []
        assert job.frame is not None
        width, height = job.frame.width, job.frame.height
        masks = _to_bool_array(value)
        if masks is None:
            self.count("sam2_masks_bad_type", "SAM2 answer for request %s is %s, not Boolean", job.request_id, _type_name(value))
            return [self._empty_answer(job, "sam2_masks_bad_type"), *self._finish()]
        mw, mh = metadata.get("width"), metadata.get("height")
        if len(masks) > 0 and ((mw is not None and mw != width) or (mh is not None and mh != height)):
            self.count("sam2_size_mismatch", "SAM2 masks are %sx%s, the frame %dx%d", mw, mh, width, height)
            return [self._empty_answer(job, "sam2_size_mismatch"), *self._finish()]
        if len(masks) % (width * height) != 0:
            self.count(
                "sam2_masks_bad_length",
                "SAM2 answer for request %s: %d values, not a multiple of %d x %d",
                job.request_id,
                len(masks),
                width,
                height,
            )
            return [self._empty_answer(job, "sam2_masks_bad_length"), *self._finish()]
        stamp = metadata.get("timestamp")
        if _is_int(stamp) and int(stamp) != job.stamp:
            self.count("sam2_stamp_mismatch", "SAM2 answer stamped %d for a request of stamp %d", stamp, job.stamp)
            return [self._empty_answer(job, "sam2_stamp_mismatch"), *self._finish()]
        out_metadata = dict(metadata)
        out_metadata.pop(JOB_KEY, None)
        # dora-sam2 copies our boxes metadata; its `encoding: "xyxy"` is the boxes', not the masks'.
        out_metadata.pop("encoding", None)
        out_metadata["timestamp"] = job.stamp
        out_metadata["width"] = width
        out_metadata["height"] = height
        if job.request_id is not None:
            out_metadata["tonav_request"] = job.request_id
        else:
            out_metadata.pop("tonav_request", None)
        n = len(masks) // (width * height)
        LOG.info("request %s (stamp %d): %d mask(s) -> mission", job.request_id, job.stamp, n)
        self.counts["answered_masks"] += 1
        return [(OUT_MASKS, masks, out_metadata), *self._finish()]


# ---------------------------------------------------------------------- helpers


def _type_name(value: Any) -> str:
    return str(value.type) if isinstance(value, pa.Array) else type(value).__name__


def _to_numpy(value: Any) -> np.ndarray:
    if isinstance(value, pa.ChunkedArray):
        value = value.combine_chunks()
    if isinstance(value, pa.Array):
        if not pa.types.is_uint8(value.type):
            raise TypeError(f"array of {value.type}")
        return value.to_numpy(zero_copy_only=False)
    array = np.asarray(value)
    if array.dtype != np.uint8:
        raise TypeError(f"array of {array.dtype}")
    return array


def _first_string(value: Any) -> str | None:
    """The first string of a Utf8 array (or a str / list of str), else None."""
    if isinstance(value, str):
        return value
    try:
        if isinstance(value, (pa.Array, pa.ChunkedArray)):
            if not (pa.types.is_string(value.type) or pa.types.is_large_string(value.type)):
                return None
            items = value.to_pylist()
        elif isinstance(value, (list, tuple, np.ndarray)):
            items = list(value)
        else:
            return None
    except (TypeError, ValueError, pa.ArrowException):
        return None
    if not items or not isinstance(items[0], str):
        return None
    return items[0]


def _to_bool_array(value: Any) -> pa.Array | None:
    """SAM2's masks as a Boolean array (UInt8 0/1 and the hub's untyped empty array too)."""
    if isinstance(value, pa.ChunkedArray):
        value = value.combine_chunks()
    if isinstance(value, pa.Array):
        if pa.types.is_boolean(value.type):
            return value
        if pa.types.is_null(value.type) and len(value) == 0:
            # dora-sam2 answers empty boxes with an untyped `pa.array([])`.
            return pa.array([], type=pa.bool_())
        if pa.types.is_uint8(value.type) and value.null_count == 0:
            return pa.array(value.to_numpy(zero_copy_only=False) != 0, type=pa.bool_())
        return None
    if isinstance(value, np.ndarray) and value.dtype in (np.bool_, np.uint8):
        return pa.array(value.ravel() != 0, type=pa.bool_())
    return None


_ARTICLE = re.compile(r"^(?:the|a|an)\s+", re.IGNORECASE)


def _noun_phrase(query: str) -> str:
    """The query without a leading article or a final period, for the prompt template:
    the mission's queries are like "the drawer" and the template already says "the"."""
    phrase = query.strip().rstrip(".").strip()
    stripped = _ARTICLE.sub("", phrase)
    return stripped or phrase


_FENCED = re.compile(r"```[a-zA-Z0-9_-]*\s*(.*?)```", re.DOTALL)


def _strip_fences(text: str) -> str:
    match = _FENCED.search(text)
    if match:
        return match.group(1).strip()
    # As the hub's parse_bbox.py: drop every line that starts with a fence.
    lines = [line for line in text.strip().splitlines() if not line.strip().startswith("```")]
    return "\n".join(lines).strip()


def parse_boxes(text: str) -> tuple[np.ndarray, list[str], str | None]:
    """Boxes (float N×4, xyxy px) and labels from the VLM's answer, or a reason they aren't.

    The answer is a JSON list of ``{"bbox_2d": [x1, y1, x2, y2], "label": ...}``, usually
    inside a ```json fence. A single object is taken as a list of one; items without a
    valid ``bbox_2d`` are skipped (all skipped -> ``"vlm_no_boxes"``).
    """
    empty = np.zeros((0, 4), dtype=np.float64)
    body = _strip_fences(text)
    if not body:
        return empty, [], "vlm_answer_empty"
    try:
        data = json.loads(body)
    except json.JSONDecodeError:
        # Prose around the JSON: try the outermost list.
        start, end = body.find("["), body.rfind("]")
        try:
            if start < 0 or end <= start:
                raise ValueError
            data = json.loads(body[start : end + 1])
        except (ValueError, json.JSONDecodeError):
            return empty, [], "vlm_answer_not_json"
    if isinstance(data, dict):
        data = [data]
    if not isinstance(data, list):
        return empty, [], "vlm_answer_not_a_list"
    boxes: list[list[float]] = []
    labels: list[str] = []
    for item in data:
        if not isinstance(item, dict):
            continue
        bbox = item.get("bbox_2d")
        if not isinstance(bbox, list) or len(bbox) != 4:
            continue
        if not all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in bbox):
            continue
        boxes.append([float(c) for c in bbox])
        label = item.get("label")
        labels.append(label if isinstance(label, str) else "")
    if not boxes:
        return empty, [], "vlm_no_boxes"
    return np.asarray(boxes, dtype=np.float64), labels, None


def clip_boxes(
    boxes: np.ndarray, labels: list[str], width: int, height: int
) -> tuple[np.ndarray, list[str], int]:
    """Boxes ordered (x1 <= x2, y1 <= y2), rounded to Int64, clipped to the image; the
    ones with no area left are dropped (their number is returned)."""
    if len(boxes) == 0:
        return np.zeros((0, 4), dtype=np.int64), [], 0
    x1 = np.minimum(boxes[:, 0], boxes[:, 2])
    x2 = np.maximum(boxes[:, 0], boxes[:, 2])
    y1 = np.minimum(boxes[:, 1], boxes[:, 3])
    y2 = np.maximum(boxes[:, 1], boxes[:, 3])
    out = np.stack([x1, y1, x2, y2], axis=1)
    out = np.rint(out)
    out[:, [0, 2]] = np.clip(out[:, [0, 2]], 0, width)
    out[:, [1, 3]] = np.clip(out[:, [1, 3]], 0, height)
    out = out.astype(np.int64)
    keep = (out[:, 2] > out[:, 0]) & (out[:, 3] > out[:, 1])
    kept_labels = [label for label, k in zip(labels, keep, strict=True) if k]
    return out[keep], kept_labels, int((~keep).sum())


# ---------------------------------------------------------------------- dora loop


def run(node: Any, bridge: MaskBridge) -> None:
    """The dora event loop: every input through `bridge.handle`, its outputs sent in order."""
    for event in node:
        kind = event.get("type")
        if kind == "INPUT":
            for output_id, array, metadata in bridge.handle(event.get("id"), event.get("value"), event.get("metadata")):
                node.send_output(output_id, array, metadata)
        elif kind == "STOP":
            break
        elif kind == "ERROR":
            LOG.error("dora error event: %s", event.get("error"))
        elif kind == "INPUT_CLOSED":
            LOG.info("input %s closed", event.get("id"))
        else:
            LOG.debug("event %s ignored", kind)
    LOG.info("stopping; counts: %s", dict(sorted(bridge.counts.items())))


def main() -> None:
    """Entry point of the dora node."""
    from dora import Node

    node = Node()  # bridges `logging` to the daemon's log
    LOG.setLevel(os.environ.get("TONAV_BRIDGE_LOG_LEVEL", "INFO").upper())
    run(node, MaskBridge.from_env())


if __name__ == "__main__":
    main()
