from activegrasp.cli.main import main

raise SystemExit(main())
