"""Experience replay: uniform, prioritised (PER) and explanation-aware (XAER) buffers.

All three share one interface and storage layout: built from Gymnasium spaces and a
capacity; ``add(obs, action, reward, next_obs, terminated, explanations=None)`` with a batch
dimension; ``sample(batch_size) -> ReplayBatch``; ``update_priorities(indices, td_errors)``;
``len()``; ``cluster_stats()``; ``state_dict()``/``load_state_dict()``; ``save``/``load``
(``ReplayBufferProtocol``). ``PrioritizedReplayBuffer`` and ``XAReplayBuffer`` are
constructors over one engine, ``clustered.ClusteredReplay``.
"""

from xaer.replay.base import ReplayBatch
from xaer.replay.explanation_aware import XAReplayBuffer
from xaer.replay.options import BUFFER_DEFAULTS, ReplayOptions
from xaer.replay.prioritized import PrioritizedReplayBuffer
from xaer.replay.protocol import ReplayBufferProtocol
from xaer.replay.uniform import ReplayBuffer

__all__ = ["BUFFER_DEFAULTS", "PrioritizedReplayBuffer", "ReplayBatch", "ReplayBuffer",
           "ReplayBufferProtocol", "ReplayOptions",
           "XAReplayBuffer"]
