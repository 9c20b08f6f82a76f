# The four nodes of the loop in lockstep, started by hand: pass it after the other two files,
#   ros2 run wmr_control <node> --ros-args --params-file config/robot.yaml
#     --params-file config/wmr_control.yaml --params-file config/lockstep.yaml
# (a `-p lockstep:=true` does not do it: rcl applies -p to every node, as a '/**' entry, and a
# node's own section in config/wmr_control.yaml wins over that). sim_plant owns /clock; the
# other three follow it.
sim_plant:
  ros__parameters:
    lockstep: true
carrot:
  ros__parameters:
    lockstep: true
    use_sim_time: true
fbl_controller:
  ros__parameters:
    lockstep: true
    use_sim_time: true
pid_controller:
  ros__parameters:
    lockstep: true
    use_sim_time: true
