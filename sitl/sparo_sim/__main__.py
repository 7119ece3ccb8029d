from sparo_sim.cli import main

raise SystemExit(main())
