import sys

from services.actor.service import ActorService
from services.common import service_main

sys.exit(service_main("actor", ActorService, threads=lambda run: run.actor.torch_threads))
