"""mob: a decentralised make-or-buy market for lunar robot teams.

The installed import name of the project. The packages live in the repository's top-level
folders the project spec names (`contracts/`, `localnet/`, `goldberg/`, `robot_client/`,
`simulation/`, `scripts/`); `mob/<name>` links to each, so they install as `mob.<name>` and no
generic top-level name (`scripts`, `contracts`, ...) lands in site-packages. Import them only
as `mob.<name>` (a meta-test refuses the bare names).
"""

__version__ = "0.1.0"
