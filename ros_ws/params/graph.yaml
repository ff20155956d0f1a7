# ROS 2 parameters shared by every node of the graph (scripts/run_graph.sh passes this file with
# --params-file; the scenario path and per-node choices are given on the command line).
/**:
  ros__parameters:
    stall_timeout: 5.0      # s without a completed step before a node gives up (peer lost)
    startup_timeout: 60.0   # s for discovery and the start-up barrier
plant:
  ros__parameters:
    realtime_factor: 0.0    # 0: as fast as the lockstep goes; 1.0: paced to the wall clock
controller:
  ros__parameters:
    ftc: true
