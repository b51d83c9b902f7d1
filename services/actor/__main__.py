import sys

from services.common import service_main
from services.actor.service import ActorService

sys.exit(service_main("actor", ActorService, threads=lambda run: run.actor.torch_threads))
