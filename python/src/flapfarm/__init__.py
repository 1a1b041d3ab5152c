"""flapfarm from Python: drive a coordinator and evaluate designs for it.

- :class:`Client` submits campaigns, follows them, reads fronts, transfers and the
  store (pandas DataFrames);
- :class:`Worker` evaluates an external problem's designs with your own Python code;
- :class:`FlapfarmError` is what every failed call raises, with its gRPC status;
- ``flapfarm.v1`` holds the gRPC stubs generated from the repository's ``proto/``.
"""

from flapfarm.client import Campaign, CampaignInfo, Client, Progress, Status
from flapfarm.errors import FlapfarmError
from flapfarm.worker import Worker

__all__ = ["Client", "Campaign", "CampaignInfo", "Progress", "Status", "FlapfarmError", "Worker"]
__version__ = "0.1.0"
