"""``python -m llm_assist.cli``: the same CLI as the ``llm-assist`` script."""

from llm_assist.cli import main

main()
