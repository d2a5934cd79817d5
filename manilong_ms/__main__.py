from manilong_ms.cli import main

main()
