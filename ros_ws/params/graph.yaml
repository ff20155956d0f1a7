# ROS 2 parameters shared by every node of the graph. scripts/run_graph.sh passes this file with
# --params-file; the per-run choices (scenario, observer, ftc, realtime factor, output) are given
# on its command line, which is why they do not appear here.
/**:
  ros__parameters:
    stall_timeout: 5.0      # s without a completed step before a node gives up (peer lost)
    startup_timeout: 60.0   # s for discovery and the start-up barrier
