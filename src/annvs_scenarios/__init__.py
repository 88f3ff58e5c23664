"""annvs_scenarios: the workspace distribution and its families (``scenarios``) and the ROS-free
closed loop that runs them (``episodes``: simulator, camera scene and servo core in one
process), for the learning pipeline, ``annvs-run``, the kernels' warm-up and the benches."""
