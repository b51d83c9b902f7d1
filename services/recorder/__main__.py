import sys

from services.common import service_main
from services.recorder.service import RecorderService

sys.exit(service_main("recorder", RecorderService, threads=lambda run: 1))
