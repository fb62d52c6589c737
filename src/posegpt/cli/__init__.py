"""The bodies of the entry points; importing this registers the config resolvers."""

from posegpt.sweeps.launch import register_slurm_resolver
from posegpt.utils.config import register_resolvers

register_resolvers()
register_slurm_resolver()
