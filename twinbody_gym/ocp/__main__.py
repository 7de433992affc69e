from twinbody_gym.ocp.cli import main

main()
