from roboaux_lab.cli import main

main()
