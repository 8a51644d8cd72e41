from idc import interrupts

interrupts.install()  # before the command's imports: a Ctrl-C or SIGTERM from here on is not lost

from idc.cli import main

main()
