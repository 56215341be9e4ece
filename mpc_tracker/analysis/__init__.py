# SPDX-License-Identifier: Apache-2.0
"""What a run did: metrics, evaluation of bags, replay-check, plots and latency statistics."""
