"""``python -m mocanet_anim.cli``: the same as the ``mocanet-anim`` command."""

from mocanet_anim.cli import main

main()
