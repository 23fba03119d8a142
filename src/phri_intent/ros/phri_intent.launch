<!-- Parameters of the phri-intent node (ROS 1), for running it next to the authors'
     CGT / MPC controllers (which read /human_target and /alpha).

     phri-intent is a pip package, not a catkin package, so roslaunch cannot start it as
     a <node>: this file loads its private parameters (namespace /phri_intent), and the
     node is started by its command, which reads them:

       roslaunch "$(python -c 'import phri_intent, pathlib; print(pathlib.Path(phri_intent.__file__).parent / "ros" / "phri_intent.launch")')" model:=/abs/path/model.pt &
       phri-intent ros /current_pose:=/my_driver/pose      # remappings as name:=new

     Include it from your own launch file with <include file="..."> and the same args.
     Every field of phri_intent.runtime.ros_core.NodeConfig is a parameter. -->
<launch>
  <arg name="model" />
  <arg name="backend" default="onnx" />
  <arg name="alpha" default="" />
  <arg name="wrench_frame" default="" />
  <arg name="wrench_cutoff_hz" default="0" />
  <group ns="phri_intent">
    <param name="model" value="$(arg model)" />
    <param name="backend" value="$(arg backend)" />
    <param name="threads" value="1" />
    <param name="alpha" value="$(arg alpha)" />
    <param name="reference_index" value="19" />
    <param name="stale_after_s" value="0.05" />
    <param name="sync_timeout_s" value="0.02" />
    <param name="target_topic" value="/human_target" />
    <param name="point_topic" value="/human_target_point" />
    <param name="alpha_topic" value="/alpha" />
    <rosparam param="wrench" subst_value="true">
      tare_samples: 0
      deadband_n: 0.0
      cutoff_hz: $(arg wrench_cutoff_hz)
      frame_id: "$(arg wrench_frame)"
    </rosparam>
  </group>
</launch>
