"""The paper's car as a policy: LiDAR -> slot -> start point -> plan -> track -> parked.

:class:`ExpertAgent` has Stable-Baselines3's ``predict`` shape and acts only on what the
car senses: the LiDAR scan in the observation (``expose_scan="observation"``; the env in
``perception="scan"`` mode, which runs no pipeline of its own for it), its own localised
(noisy) pose, its speed and steering angle. It never reads the true scene, the
observation's goal entries or ``info``. Its pedals go through the env's ``"pedals"`` action
mode, as the paper's car drives its brake and accelerator.

A state machine, as the paper's car (section 5), one unit per phase:

``search`` (:mod:`.search`, :mod:`.detect`)
    Drive along the aisle at ``search_speed``, keeping at least ``search_gap`` between the
    car's right flank and the parked row, and accumulate every scan in the world frame
    (:class:`~.lidar_map.LidarMap`). Every ``detect_every`` steps look for a slot on the
    map's rectangles and measure it (:func:`~.slot_estimate.estimate_slot`); take it once
    ``confirmations`` measurements in a row agree. No slot and the row has ended: ``stopped``.
``approach`` (:mod:`.start_point`, :mod:`.track`)
    Drive to the paper's start point (E plus its run of one car length, eq 12-13 / 16-18)
    along a smooth lane change (quintic lateral offset), and stop there.
``plan`` (:mod:`.plan`)
    Measure the slot once more from everything seen and plan from the car's pose to the
    goal: the improved RRT (default) or Hybrid A*. No path: ``nudge`` (move
    ``nudge_distance``) and plan again, up to ``plan_attempts`` times.
``park`` (:mod:`.track`)
    Track the plan (:class:`controllers.PathTracker` for the steering, the paper's fuzzy
    pedals :class:`controllers.FuzzySpeedController` for the speed). Further from the path
    than ``max_deviation``: stop and plan again from where the car is.
``parked`` (:mod:`.park`) / ``stopped`` / ``failed``
    Hold the brake. Parked with an error (to its own goal estimate) above ``final_position``
    or ``final_heading_deg``: plan a correction, up to ``corrections`` times.

In every phase that drives, the way ahead is swept for obstacles in the latest scan
(:mod:`.guard`): the desired speed falls with the free distance, so the fuzzy brake stops
the car before a pedestrian or a car in its way; it waits while the way is blocked, and
following a path it plans again after ``replan_blocked_s``. The map forgets what a later
scan sees through (:meth:`~.lidar_map.LidarMap.add_scan`), so a mover leaves no trail in it.

Nothing inside an episode raises: an exception is caught, written to ``last_error``,
and the car brakes (phase ``failed``).

On a TPCAP case (env kind 'tpcap', ``autopark/TPCAP-v0``) the expert is handed the map
instead, as the competition hands it to the planner: the case file's polygons and goal
(:mod:`.known_map`, privileged); it starts in ``plan`` and never searches, and asks the env
for no scans. Its pose, speed and steering are sensed as on any scene.

The goal is the env's: the rear-axle pose of the car body centred in the slot (parallel:
heading along the row; perpendicular: reversed in, heading row + pi / 2; angled: along the
bay, rear in or nose in as its slant says), estimated from the
detections. The car's pose is the localisation fused with odometry (:class:`PoseFilter`).
The phase units share one :class:`~.episode.Episode` (:mod:`.episode`).
"""

from agents.policies.expert.agent import ExpertAgent
from agents.policies.expert.config import PLANNERS, ExpertConfig
from agents.policies.expert.episode import PHASES
from agents.policies.expert.pose_filter import PoseFilter

__all__ = ["ExpertAgent", "ExpertConfig", "PoseFilter", "PLANNERS", "PHASES"]
