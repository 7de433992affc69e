from twinbody_gym.library.build import main

raise SystemExit(main())
