from synergrasp.cli import main

main()
