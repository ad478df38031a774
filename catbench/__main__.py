from catbench.cli import main

raise SystemExit(main())
