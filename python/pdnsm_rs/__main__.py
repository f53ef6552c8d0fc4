"""`python -m pdnsm_rs` is the `pdnsm` command."""

from pdnsm_rs.cli import entry

entry()
