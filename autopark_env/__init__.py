"""autopark: a parking-lot Gymnasium environment with a simulated HDL-32E LiDAR.

``import autopark_env`` registers the environments (string entry points: the simulator is
imported only when an env is made), and exposes the light-weight vehicle and geometry
helpers, which import neither gymnasium's envs nor highway-env.
"""

from autopark_env.geometry import wrap_angle
from autopark_env.registration import register_envs
from autopark_env.vehicle_params import DEFAULT_CAR, TPCAP_CAR, VehicleParams

__all__ = ["VehicleParams", "DEFAULT_CAR", "TPCAP_CAR", "wrap_angle", "ENV_IDS"]
__version__ = "0.1.0"

ENV_IDS = register_envs()
