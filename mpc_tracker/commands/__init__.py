# SPDX-License-Identifier: Apache-2.0
"""Subcommands of the offline ``mpc-tracker`` command, one module each."""
