# crane_scene: the crane as a 3D scene (visualization_msgs/MarkerArray on /crane/scene).
# Frame 'crane', drawn z up; marker points are contract coordinates (z down), see crane_ros/analysis/scene.py.
crane_scene:
  ros__parameters:
    rate: 40.0              # [Hz] scenes per second of graph time (contract: 30-50 Hz)
    x_range: [-1.0, 30.0]   # [m] bridge span drawn (trolley travel; the controller's x_range)
    y_range: [-1.0, 60.0]   # [m] rail length drawn (bridge travel; the controller's y_range)
    rail_depth: 0.6         # [m] rails this far below the suspension point
    payload_size: 0.8       # [m] edge of the payload cube
    queue_depth: 200        # [-] history of the polled state subscriptions
