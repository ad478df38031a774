from catbench.kernels import console_main

raise SystemExit(console_main())
