"""The bodies of the entry points; importing this registers the config resolvers."""

from posegpt.utils.config import register_resolvers

register_resolvers()
