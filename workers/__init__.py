"""Background workers on Redis: Dramatiq actors that prepare meshes, build scene fields and plan grasps.

The API (``service``) talks to them through :class:`workers.client.JobClient` when ``REDIS_URL`` is set; the
workers never import the API. Start them with ``reachgrasp worker`` or ``dramatiq workers.actors``. Importing
this package loads neither Dramatiq's broker nor the core's numba kernels.
"""
