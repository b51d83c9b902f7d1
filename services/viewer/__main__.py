import sys

from services.common import service_main
from services.viewer.service import ViewerService

sys.exit(service_main("viewer", ViewerService, threads=lambda run: 1))
