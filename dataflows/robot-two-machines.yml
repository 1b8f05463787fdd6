# TONAV on the real robot over two machines (dora-rs 1.1 `deploy:`; see ROBOT.md).
#
# The same graph as robot.yml. Machine `robot` (the robot's onboard computer, with the
# RealSense on USB and the Piper on CAN) runs the camera and the mission; machine `gpu` (a
# workstation with a CUDA GPU) runs the bridge, the VLM and SAM2. The bridge must stay on
# the machine of the VLM and SAM2: it sends each of them a frame and, later, the prompt or
# boxes for it, and relies on the frame arriving first (dora orders the messages of one
# input, not those of different inputs).
#
# The repository is checked out at /opt/tonav on both machines (the mission binary built
# there on `robot`), so every path is absolute and every node's working_dir is /opt/tonav.
# Start: a coordinator on `gpu` (`dora coordinator --interface 0.0.0.0`), one daemon on
# each machine (`dora daemon --machine-id robot|gpu -c <gpu's IP>`), then
# `dora build` / `dora start /opt/tonav/dataflows/robot-two-machines.yml` from a CLI that
# points at the coordinator. Not runnable with `dora run` (it refuses `deploy:`).
nodes:
  # Intel RealSense D4xx (dora-hub node, Python): colour (UInt8 rgb8) and depth aligned to
  # it (UInt16 mm), both stamped `timestamp` = time.time_ns() on `robot`.
  - id: camera
    deploy:
      machine: robot
      working_dir: /opt/tonav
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

  # Our bridge (Python): frames cached by capture stamp; frame + prompt to the VLM, frame +
  # boxes to SAM2, masks back to the mission with the capture stamp. Every camera frame
  # crosses the network to it (640x480 rgb8 at 30 Hz: about 28 MB/s).
  - id: bridge
    deploy:
      machine: gpu
      working_dir: /opt/tonav
    path: /opt/tonav/dataflows/nodes/tonav_mask_bridge.py
    inputs:
      image:
        source: camera/image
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
      IMAGE_RESIZE_RATIO: "1.0"
      # A request can overtake its frame on the way from `robot`: wait for the frame.
      TONAV_BRIDGE_EARLY_WAIT_S: "0.5"

  # Open-vocabulary detector (dora-hub node, Python): Qwen2.5-VL-3B-Instruct, JSON boxes as
  # text. HF weights at start; CUDA GPU.
  - id: vlm
    deploy:
      machine: gpu
      working_dir: /opt/tonav
    build: pip install dora-qwen2-5-vl==0.5.0
    path: dora-qwen2-5-vl
    inputs:
      image: bridge/vlm_image
      text: bridge/vlm_text
    outputs:
      - text
    env:
      IMAGE_RESIZE_RATIO: "1.0"

  # Segmenter (dora-hub node, Python): SAM2 (facebook/sam2-hiera-large), one Boolean mask per
  # box. HF weights at start; CUDA GPU.
  - id: sam2
    deploy:
      machine: gpu
      working_dir: /opt/tonav
    build: pip install dora-sam2==0.5.0
    path: dora-sam2
    inputs:
      image: bridge/sam2_image
      boxes2d: bridge/boxes2d
    outputs:
      - masks

  # Our mission node (Rust, tonav-dora --features robot): drives the Piper (CAN) and the Go2
  # through its own drivers; its only output is the mask request.
  - id: mission
    deploy:
      machine: robot
      working_dir: /opt/tonav
    path: /opt/tonav/target/release/tonav-dora-mission
    args: --robot --scenario /opt/tonav/tonav-sim/scenarios/drawer.toml --arm can0 --base go2 --report /opt/tonav/mission-report.json
    inputs:
      image:
        source: camera/image
        queue_size: 1
      depth:
        source: camera/depth
        queue_size: 1
      masks: bridge/masks
    outputs:
      - mask_request
