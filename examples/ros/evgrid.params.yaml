# evgrid-ros parameters for the two-laser recording ../shared/data/obstacle_detector/scans_demo.bag
# (front and rear scanner on a robot standing at the origin of "map"; extrinsics from the
# recording's launch/demo.launch, see ../shared/data/SOURCES.md).
#
#   evgrid-ros --ros-args --params-file examples/ros/evgrid.params.yaml
#
# Every parameter is read once at start-up; `evgrid-ros --help` lists them all (generated from
# the fields of DetectorParams, PipelineParams and StreamParams, as `evgrid run`'s options).
evgrid:
  ros__parameters:
    # TOPIC[@FRAME][=x,y,yaw] as `evgrid run --sensor`: the pose (m, m, rad) on the robot.
    # The first sensor is the clock: every step is one of its messages.
    sensors: ["/front_scan=0.23565,-0.0005,0.0", "/rear_scan=-0.23832,0.00542,3.141592"]
    sensor_types: ["LaserScan"]        # one per sensor, or one for all (LaserScan, PointCloud2, OccupancyGrid)
    odom_topic: ""                     # nav_msgs/Odometry of a moving robot (empty: none)
    use_tf: true                       # /tf and /tf_static, when tf2_msgs is installed
    cache_duration: 10.0               # s of /tf and odometry kept (tf2's buffer: 10 s)
    fixed_frame: "map"                 # frame of the grids and markers
    robot_frame: ""                    # frame the extrinsics refer to when poses come from tf
    resolution: 0.05                   # metres per cell
    size: 0.0                          # window side (m); 0: 2 * range_max + 1 (here 12.2 m)
    sensor_grid: "memory"              # "memory" (hit/miss memory per sensor) or "scan"
    memory_decay: 0.7
    alpha_sensors: [0.05]              # eq. 5: one value for every sensor, or one per sensor
    alpha_pred: 0.2                    # eq. 8
    temporal_conflict: "paper"         # or "liu"
    decision: "categorical"            # or "graded"
    coverage: "paper"                  # or "observed": judge a cell by the lasers that see it
    derived_thresholds: false          # true: derive_thresholds(alpha_pred) instead of the paper's
    scan_matching: ""                  # "": scan-matched poses with odom_topic or tf, none here (a static robot); true: also laser odometry; false: off
    min_object_cells: 2
    sync_tolerance: 0.05               # s, pairing with the clock sensor (evgrid run's default)
    sync_timeout: 0.2                  # s, longest wait for the other sensors
    pose_tolerance: 0.1                # s; scans farther from odometry/tf are skipped and counted
    time_offsets: [""]                 # "SENSOR=S": poses at stamp + S (odometry lagging scans)
    max_range: 0.0                     # m; 0: each scan's range_max
    queue_size: 1                      # sets waiting for processing; older ones are dropped (the default: newest outputs, README "On a robot (ROS 2)", "Why queue_size is 1")
    marker_lifetime: 0.5               # s
    grid_depth: 50                     # keep-last depth of the output publishers (re-sends)
