# The whole mission as a dataflow, everything simulated, on one machine: for each of
# the three tasks a simulator node, its ground-truth segmenter and the mission node.
#
#   cargo build --release -p tonav-dora
#   dora run dataflows/sim.yml          # from the repository root
#
# Each mission writes its report (the JSON `tonav sim --report` writes) and the
# dataflow's statistics to out/dataflow/ under the repository root. The simulator steps
# when the mission asks (`advance`), so each run is repeatable and as fast as the
# machine allows. Message layouts: tonav-dora/README.md.
nodes:

  # --- drawer ---
  - id: sim-drawer
    path: ../target/release/tonav-dora-sim
    args: --scenario ../tonav-sim/scenarios/drawer.toml
    inputs:
      advance: mission-drawer/advance
      twist: mission-drawer/twist
      joint_command: mission-drawer/joint_command
    outputs: [image, depth, instances, odometry, joint_state, sim_state]

  - id: segmenter-drawer
    path: ../target/release/tonav-dora-sim-segmenter
    args: --scenario ../tonav-sim/scenarios/drawer.toml
    inputs:
      instances: sim-drawer/instances
      mask_request: mission-drawer/mask_request
    outputs: [masks]

  - id: mission-drawer
    path: ../target/release/tonav-dora-mission
    args: --sim --scenario ../tonav-sim/scenarios/drawer.toml --report ../out/dataflow/drawer-report.json --stats ../out/dataflow/drawer-stats.json
    inputs:
      image: sim-drawer/image
      depth: sim-drawer/depth
      odometry: sim-drawer/odometry
      joint_state: sim-drawer/joint_state
      sim_state: sim-drawer/sim_state
      masks: segmenter-drawer/masks
    outputs: [advance, twist, joint_command, mask_request]

  # --- lamp ---
  - id: sim-lamp
    path: ../target/release/tonav-dora-sim
    args: --scenario ../tonav-sim/scenarios/lamp.toml
    inputs:
      advance: mission-lamp/advance
      twist: mission-lamp/twist
      joint_command: mission-lamp/joint_command
    outputs: [image, depth, instances, odometry, joint_state, sim_state]

  - id: segmenter-lamp
    path: ../target/release/tonav-dora-sim-segmenter
    args: --scenario ../tonav-sim/scenarios/lamp.toml
    inputs:
      instances: sim-lamp/instances
      mask_request: mission-lamp/mask_request
    outputs: [masks]

  - id: mission-lamp
    path: ../target/release/tonav-dora-mission
    args: --sim --scenario ../tonav-sim/scenarios/lamp.toml --report ../out/dataflow/lamp-report.json --stats ../out/dataflow/lamp-stats.json
    inputs:
      image: sim-lamp/image
      depth: sim-lamp/depth
      odometry: sim-lamp/odometry
      joint_state: sim-lamp/joint_state
      sim_state: sim-lamp/sim_state
      masks: segmenter-lamp/masks
    outputs: [advance, twist, joint_command, mask_request]

  # --- toilet-lid ---
  - id: sim-toilet-lid
    path: ../target/release/tonav-dora-sim
    args: --scenario ../tonav-sim/scenarios/toilet_lid.toml
    inputs:
      advance: mission-toilet-lid/advance
      twist: mission-toilet-lid/twist
      joint_command: mission-toilet-lid/joint_command
    outputs: [image, depth, instances, odometry, joint_state, sim_state]

  - id: segmenter-toilet-lid
    path: ../target/release/tonav-dora-sim-segmenter
    args: --scenario ../tonav-sim/scenarios/toilet_lid.toml
    inputs:
      instances: sim-toilet-lid/instances
      mask_request: mission-toilet-lid/mask_request
    outputs: [masks]

  - id: mission-toilet-lid
    path: ../target/release/tonav-dora-mission
    args: --sim --scenario ../tonav-sim/scenarios/toilet_lid.toml --report ../out/dataflow/toilet-lid-report.json --stats ../out/dataflow/toilet-lid-stats.json
    inputs:
      image: sim-toilet-lid/image
      depth: sim-toilet-lid/depth
      odometry: sim-toilet-lid/odometry
      joint_state: sim-toilet-lid/joint_state
      sim_state: sim-toilet-lid/sim_state
      masks: segmenter-toilet-lid/masks
    outputs: [advance, twist, joint_command, mask_request]
