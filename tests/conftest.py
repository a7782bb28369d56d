"""Shared fixtures. Test modules live in folders that mirror the packages; the helpers here
(cli_helpers, model_fixtures) sit in tests/, which pytest puts on sys.path for this file."""

from model_fixtures import model_dataset, tiny_run  # noqa: F401  (pytest fixtures, shared by every folder)
