"""The `popout` subcommands that belong to no one component: each module is imported only
when `pipelines.cli` runs one of its commands."""
