# TONAV on the real robot, everything on one machine (dora-rs 1.1; see ROBOT.md).
#
#   camera --image/depth--> mission --mask_request--> bridge --vlm_image/vlm_text--> vlm
#   camera --image--> bridge            bridge <--text-- vlm
#   bridge --sam2_image/boxes2d--> sam2 --masks--> bridge --masks--> mission
#
# The bridge must stay on the machine of the VLM and SAM2 (see robot-two-machines.yml).
#
# Run from the repository root: `dora run dataflows/robot.yml` (or `dora up` then
# `dora start dataflows/robot.yml --attach`). Paths are relative to this folder.
nodes:
  # Intel RealSense D4xx (dora-hub node, Python, needs pyrealsense2 and the camera on USB 3):
  # one colour frame (UInt8 rgb8, H*W*3) and one depth frame aligned to it (UInt16 mm) per
  # tick, both stamped `timestamp` = time.time_ns().
  - id: camera
    build: pip install dora-pyrealsense==0.5.0
    path: dora-pyrealsense
    inputs:
      tick: dora/timer/millis/33
    outputs:
      - image
      - depth
    env:
      IMAGE_WIDTH: 640
      IMAGE_HEIGHT: 480
      ENCODING: rgb8

  # Our bridge (Python, nodes/tonav_mask_bridge.py): keeps the last second of frames by
  # capture stamp; sends the requested frame to the VLM and to SAM2, then the prompt to the
  # VLM, then the VLM's boxes to SAM2, and SAM2's masks back to the mission with the
  # capture stamp.
  - id: bridge
    path: nodes/tonav_mask_bridge.py
    inputs:
      image:
        source: camera/image
        # Frames the mission may ask for must not be dropped while the bridge is busy (the
        # queue sizes also size the node's shared ingress channel: see ROBOT.md §8).
        queue_size: 30
      mask_request: mission/mask_request
      text: vlm/text
      masks: sam2/masks
      # Sends the held prompt (see the node's docs) and answers timed-out requests.
      tick: dora/timer/millis/10
    outputs:
      - vlm_image
      - vlm_text
      - sam2_image
      - boxes2d
      - masks
    env:
      # Must equal the VLM's: the boxes are scaled back by int(1 / ratio).
      IMAGE_RESIZE_RATIO: "1.0"

  # Open-vocabulary detector (dora-hub node, Python): Qwen2.5-VL-3B-Instruct answers the
  # prompt "Output the bounding box of the <query>." with JSON boxes as text. Loads its
  # weights from the Hugging Face Hub at start (or MODEL_NAME_OR_PATH); wants a CUDA GPU.
  - id: vlm
    build: pip install dora-qwen2-5-vl==0.5.0
    path: dora-qwen2-5-vl
    inputs:
      # The hub node caches frames under the input id and the bridge's prompt names it
      # (`image_id: "image"`): keep these ids.
      image: bridge/vlm_image
      text: bridge/vlm_text
    outputs:
      - text
    env:
      IMAGE_RESIZE_RATIO: "1.0"

  # Segmenter (dora-hub node, Python): SAM2 (facebook/sam2-hiera-large) turns the boxes
  # into one Boolean H*W mask per box. Needs a CUDA GPU and its weights from the HF Hub.
  - id: sam2
    build: pip install dora-sam2==0.5.0
    path: dora-sam2
    inputs:
      image: bridge/sam2_image
      boxes2d: bridge/boxes2d
    outputs:
      - masks

  # Our mission node (Rust, tonav-dora, built with --features robot): navigation and
  # manipulation. In --robot mode it drives the Piper arm (CAN) and the Go2 base through its
  # own drivers, so its only output is the mask request.
  - id: mission
    path: ../target/release/tonav-dora-mission
    args: --robot --scenario ../tonav-sim/scenarios/drawer.toml --arm can0 --base go2 --report mission-report.json
    inputs:
      # Only the freshest frame matters.
      image:
        source: camera/image
        queue_size: 1
      depth:
        source: camera/depth
        queue_size: 1
      masks: bridge/masks
    outputs:
      - mask_request
