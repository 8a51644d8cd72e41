from idc.cli import main

main()
