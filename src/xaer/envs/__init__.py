"""Rule-dense driving environments, registered under the ``xaer/`` Gymnasium namespace."""

from xaer.envs.registration import register_all

register_all()
