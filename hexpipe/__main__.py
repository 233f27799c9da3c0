from hexpipe.cli import main

raise SystemExit(main())
